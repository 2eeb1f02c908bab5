"""Report figures drawn from ``results.json`` (the per-stage figures are copied, not redrawn)."""

from __future__ import annotations

import numpy as np

from multiscale import DARCY

__all__ = ["evolution_figure", "k_porosity_figure"]

COLOURS = {"band": "tab:blue", "host": "tab:red", "image": "tab:green"}


def _figure(**kwargs):
    """A :class:`matplotlib.figure.Figure` not tied to pyplot: no global state, no backend switch."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def evolution_figure(results: dict, path) -> None:
    """Porosity, mean Euler characteristic and k (normal, parallel) vs shear strain, band and host.

    Parameters
    ----------
    results : dict
        The ``results.json`` document (:func:`multiscale.report.build_results`); every snapshot
        needs its ``band`` and ``host`` rows. Strains [-] are plotted in percent, k in [darcy].
    path : str or Path
        The image file to write (format from its suffix, e.g. ``.png``).
    """
    snaps = results["snapshots"]
    strain = [100 * s["strain"] for s in snaps]
    fig = _figure(figsize=(13, 3.8), dpi=120)
    axes = fig.subplots(1, 3)
    for region in ("band", "host"):
        c = COLOURS[region]
        rows = [s[region] for s in snaps]
        axes[0].plot(strain, [r["porosity"] for r in rows], "o-", color=c, label=region)
        if rows[0]["euler_mean"] is not None:
            axes[1].plot(strain, [r["euler_mean"] for r in rows], "o-", color=c, label=f"{region}, voxels")
        if rows[0].get("euler_exact_mean") is not None:
            axes[1].plot(strain, [r["euler_exact_mean"] for r in rows], "s--", color=c, label=f"{region}, exact")
        if rows[0]["k_normal_darcy"] is not None:
            axes[2].plot(strain, [r["k_normal_darcy"] for r in rows], "o-", color=c, label=f"{region}, normal (z)")
            axes[2].plot(strain, [r["k_parallel_darcy"] for r in rows], "s--", color=c,
                         label=f"{region}, parallel (x)")
    vox, d50 = results.get("euler_voxels_per_d50"), results.get("d50")
    at = f"\n({vox:.3g} voxels per d50, cells of {results['cell_size'] / d50:.3g} d50)" if vox and d50 else ""
    for ax, label in zip(axes, ("porosity (voxel cells)", f"Euler characteristic of the pores (cell mean){at}",
                                "k upscaled by FEM [D]")):
        ax.set_xlabel("shear strain [%]")
        ax.set_ylabel(label)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def k_porosity_figure(results: dict, path) -> None:
    """Cell permeability (mean of the diagonal) vs porosity at every snapshot, with Kozeny-Carman.

    Parameters
    ----------
    results : dict
        The ``results.json`` document: the cells' LBM tensors ``k_cells`` [m^2] (plotted as
        trace/3 in [darcy]) and porosities ``porosity_cells`` per region, and ``d50`` [m] for the
        Kozeny-Carman curve (drawn when ``d50`` is known).
    path : str or Path
        The image file to write (format from its suffix, e.g. ``.png``).

    References
    ----------
    .. [1] Carman, P. C. (1937). Fluid flow through granular beds. Trans. Inst. Chem. Eng. 15,
       150-166.
    """
    from multiscale.upscale import kozeny_carman

    fig = _figure(figsize=(5.5, 4.2), dpi=130)
    ax = fig.add_subplot()
    porosities, drawn = [], False
    snaps = results["snapshots"]
    markers = "osD^v<>ph*"  # one per snapshot (in order), the colour per region
    for region in ("band", "host", "image"):
        for s, snap in enumerate(snaps):
            r = snap.get(region)
            if not r or not r.get("k_cells"):
                continue
            xs = r["porosity_cells"]
            ys = [float(np.trace(np.asarray(k))) / 3 / DARCY for k in r["k_cells"]]
            # a log axis has no place for k = 0 (cells without a percolating path): counted in the legend
            shown = [(x, y) for x, y in zip(xs, ys) if y > 0]
            zero = f", {len(xs) - len(shown)} with k = 0 not shown" if len(shown) < len(xs) else ""
            when = "" if snap["strain"] is None else f", {100 * snap['strain']:g} %"
            ax.scatter([x for x, _ in shown], [y for _, y in shown], s=14, color=COLOURS[region], alpha=0.7,
                       marker=markers[s % len(markers)], label=f"{region} cells (LBM){when}{zero}")
            porosities, drawn = porosities + list(xs), drawn or bool(shown)
    d50 = results.get("d50")
    if d50 and porosities:
        n = np.linspace(max(0.05, min(porosities) - 0.03), min(0.9, max(porosities) + 0.03), 100)
        ax.plot(n, kozeny_carman(n, d50) / DARCY, "k-", lw=1, label=f"Kozeny-Carman, d = d50 = {d50:.3g} m")
        drawn = True
    if drawn:  # only positive values are drawn; with none, a log axis would warn
        ax.set_yscale("log")
    ax.set_xlabel("cell porosity")
    ax.set_ylabel("k = trace/3 [D]")
    ax.set_title("Cell permeability against porosity, every snapshot", fontsize=9)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path)

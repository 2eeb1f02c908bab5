"""Report figures drawn from ``results.json`` (the per-stage figures are copied, not redrawn)."""

from __future__ import annotations

import numpy as np

from multiscale import DARCY

__all__ = ["evolution_figure", "fabric_figure", "k_porosity_figure"]

COLOURS = {"band": "tab:blue", "host": "tab:red", "image": "tab:green"}


def _figure(**kwargs):
    """A :class:`matplotlib.figure.Figure` not tied to pyplot: no global state, no backend switch."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def _cells_range(rows: list, values) -> np.ndarray | None:
    """(2, S) least and largest of each snapshot's cells' ``values(row)`` (the scatter the report's
    band-host checks weigh), or None where a snapshot has none."""
    spans = [values(r) for r in rows]
    if not all(spans):
        return None
    return np.array([[min(v) for v in spans], [max(v) for v in spans]])


def _ranged(ax, strain, centre, rows, values, style: str, colour: str, label: str) -> None:
    """``centre`` against ``strain``, with a bar over the range of each snapshot's cells where recorded
    (drawn on its own: the FEM value of a few cells may lie outside their LBM range)."""
    ax.plot(strain, centre, style, color=colour, label=label, markersize=4)
    span = _cells_range(rows, values)
    if span is not None:
        ax.vlines(strain, span[0], span[1], color=colour, lw=0.8)
        for end in span:
            ax.plot(strain, end, "_", color=colour, markersize=5)


def _paper_marks(ax, results: dict, key: str, scale: float = 1.0, what: str = "") -> None:
    """The paper's band and host values of ``key`` at 0 and 12 % (open marks, labelled "the paper"
    and ``what``), when the plotted strains reach 12 %; k as the darcy value of this scene's d50 that
    has the paper's k / d50^2."""
    from multiscale.report import PAPER

    strains = [s["strain"] for s in results["snapshots"]]
    if None in strains or max(strains) < 0.115:
        return
    for region in ("band", "host"):
        values = PAPER[key][region]
        values = values if isinstance(values, tuple) else (None, values)
        points = [(e, v * scale) for e, v in zip((0.0, 12.0), values) if v is not None]
        ax.plot(*zip(*points), "D", mfc="none", color=COLOURS[region], ms=7, mew=1.2,
                label=f"{region}, the paper{what}")


def evolution_figure(results: dict, path) -> None:
    """Porosity, mean Euler characteristic and k (normal, parallel) vs shear strain, band and host.

    Bars span the least and largest value of each region's cells (the scatter against which the
    report weighs band minus host); open diamonds are the paper's values at 0 and 12 % (k as
    k / d50^2, read on the right-hand axis; χ on voxels of a resolution the paper does not give, of
    4-d50 cells: drawn beside cells of 4 d50 only, as χ grows with a cell's volume).

    Parameters
    ----------
    results : dict
        The ``results.json`` document (:func:`multiscale.report.build_results`); every snapshot
        needs its ``band`` and ``host`` rows. Strains [-] are plotted in percent, k in [darcy].
    path : str or Path
        The image file to write (format from its suffix, e.g. ``.png``).
    """
    from multiscale.report.text import PAPER_D50, _cell_k

    snaps = results["snapshots"]
    strain = [100 * s["strain"] for s in snaps]
    vox, d50 = results.get("euler_voxels_per_d50"), results.get("d50")
    res = f", {vox:.3g} voxels per d50" if vox else ""
    fig = _figure(figsize=(13.5, 5.4), dpi=120)
    axes = fig.subplots(1, 3)
    for region in ("band", "host"):
        c, rows = COLOURS[region], [s[region] for s in snaps]
        n = rows[-1].get("cells")
        cells = f" ({n} cells)" if n else ""
        _ranged(axes[0], strain, [r["porosity"] for r in rows], rows, lambda r: r.get("porosity_cells"), "o-", c,
                   region + cells)
        if rows[0]["euler_mean"] is not None:
            _ranged(axes[1], strain, [r["euler_mean"] for r in rows], rows, lambda r: r.get("euler_cells"), "o-",
                       c, f"{region}, voxels{res}")
        if rows[0].get("euler_exact_mean") is not None:
            _ranged(axes[1], strain, [r["euler_exact_mean"] for r in rows], rows,
                       lambda r: r.get("euler_exact_cells"), "s--", c, f"{region}, exact (no voxels)")
        if rows[0]["k_normal_darcy"] is not None:
            for key, axis, style, word in (("k_normal_darcy", 2, "o-", "normal (z)"),
                                           ("k_parallel_darcy", 0, "s--", "parallel (x)")):
                _ranged(axes[2], strain, [r[key] for r in rows], rows, lambda r, a=axis: _cell_k(r, a), style, c,
                           f"{region}, {word}")
    _paper_marks(axes[0], results, "porosity")
    # chi counts grow with a cell's volume: the paper's, of 4-d50 cells, beside cells of that size only
    # (tiny's 2-d50 cells read -20 against its -400, a flat line on that axis)
    if snaps[0]["band"]["euler_mean"] is not None and d50 and abs(results["cell_size"] / d50 - 4) <= 0.2:
        _paper_marks(axes[1], results, "euler_mean", what=" (voxels, its resolution not given)")
    if d50 and snaps[-1]["band"]["k_normal_darcy"] is not None:
        unit = d50**2 / DARCY  # darcy per unit of k / d50^2
        _paper_marks(axes[2], results, "k_normal_darcy", PAPER_D50**-2 * DARCY * unit, "'s k / d50², normal")
        axes[2].set_yscale("log")
        right = axes[2].secondary_yaxis("right", functions=(lambda k: k / unit, lambda r: r * unit))
        right.set_ylabel("k / d50² [-]")
    titles = ("(a) porosity of the voxel cells", "(b) Euler characteristic of the pores",
              "(c) k upscaled by FEM")
    ylabels = ("porosity [-]", "χ (cell mean)", "k [D]")
    for ax, title, label in zip(axes, titles, ylabels):
        if len(strain) <= 13:
            ax.set_xticks(strain)  # the snapshots' strains
        ax.set_xlabel("shear strain [%]")
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9)
        if ax.get_legend_handles_labels()[0]:  # below the panel: the curves and the paper's marks fill it
            ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    cells = f" of {results['cell_size'] / d50:.3g} d50" if d50 else ""
    fig.suptitle(f"Band and host cells{cells} against shear strain; bars: range of the region's cells "
                 "(LBM k for the cells); the paper's lengths read as 1 mm = 1 d50", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)


def fabric_figure(results: dict, path) -> None:
    """The contact fabric of band and host against shear strain: φ1 − φ3 with its 95 % interval and the
    level of isotropic sampling, the major axis's angle in the x-z plane, and the coordination number.

    Parameters
    ----------
    results : dict
        The ``results.json`` document; the snapshots whose band and host have a ``fabric`` are drawn
        (strains [-] in percent).
    path : str or Path
        The image file to write (format from its suffix).
    """
    from multiscale.homogenize import ISOTROPIC_SAMPLING, isotropic_level
    from multiscale.report.text import _fabric_snapshots, _isotropic

    snaps = _fabric_snapshots(results)
    strain = [100 * s["strain"] for s in snaps]
    fig = _figure(figsize=(13.5, 4.6), dpi=120)
    axes = fig.subplots(1, 3)
    for region in ("band", "host"):
        rows, c = [s[region]["fabric"] for s in snaps], COLOURS[region]
        _deviator_bars(axes[0], strain, rows, "o-", c, 4, f"{region} (95 %, jackknife over x-y tiles)")
        axes[0].plot(strain, [isotropic_level(f["contacts"]) for f in rows], ":", color=c, lw=1,
                     label=f"{region}: {ISOTROPIC_SAMPLING:g}/√M, isotropic sampling")
        strong = [f.get("strong") for f in rows]
        if all(strong):
            _deviator_bars(axes[0], strain, strong, "s--", c, 3, f"{region}, strong network (f_n > mean)")
        # the axis of a fabric within isotropic sampling is the noise's: not drawn
        axes[1].plot(strain, [np.nan if _isotropic(f) else f["angle_xz_deg"] for f in rows], "o-", color=c, ms=4,
                     label=f"{region}, fabric")
        stress = [s[region].get("stress") for s in snaps]
        if all(stress):  # not where the fabric is isotropic: at the start the stress is too, its axis noise
            angles = [np.nan if _isotropic(f) else _compression_axis(sigma) for f, sigma in zip(rows, stress)]
            axes[1].plot(strain, angles, "x:", color=c, ms=5, label=f"{region}, Love–Weber stress's compression axis")
        axes[2].plot(strain, [f["coordination"] for f in rows], "o-", color=c, ms=4, label=region)
    axes[1].axhline(135.0, color="0.4", ls="--", lw=1, label="135°: simple shear's compression axis")
    titles = ("(a) fabric anisotropy φ1 − φ3 of the contact normals", "(b) major axes in the x-z plane",
              "(c) coordination number")
    ylabels = ("φ1 − φ3 [-]", "angle from x towards z [°]", "load-bearing contacts per grain [-]")
    for ax, title, label in zip(axes, titles, ylabels):
        if len(strain) <= 13:
            ax.set_xticks(strain)
        ax.set_xlabel("shear strain [%]")
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    fig.suptitle("Contact fabric (Satake's tensor of the load-bearing contacts' normals) in the slabs of the band "
                 "and the host", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)


def _deviator_bars(ax, strain, rows, style: str, colour: str, size: int, label: str) -> None:
    """φ1 − φ3 of fabric rows against strain, with their 95 % bars where each has an error and is not
    isotropic within its sampling (there the jackknife is the noise's)."""
    from multiscale.report.text import _isotropic, _z95

    error = [np.nan if f["deviator_se"] is None or _isotropic(f) else _z95(f) * f["deviator_se"] for f in rows]
    ax.errorbar(strain, [f["deviator"] for f in rows], yerr=error, fmt=style, color=colour, ms=size, capsize=3,
                label=label)


def _compression_axis(stress) -> float:
    """Inclination [°, 0-180] in the x-z plane, from +x towards +z, of the most compressive principal
    direction of a Love-Weber stress (tension positive)."""
    from multiscale.homogenize import inclination_xz

    values, vectors = np.linalg.eigh(0.5 * (np.asarray(stress) + np.asarray(stress).T))
    axis = vectors[:, 0]  # the most negative: the largest compression
    return inclination_xz(axis) if axis[0] or axis[2] else 0.0  # along y: no inclination, as Fabric.angle_xz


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
    from matplotlib import colormaps
    from matplotlib.colors import Normalize
    from matplotlib.ticker import FuncFormatter, LogLocator

    from multiscale.upscale import kozeny_carman

    fig = _figure(figsize=(6.0, 4.4), dpi=130)
    ax = fig.add_subplot()
    porosities, drawn, points = [], False, []
    snaps = results["snapshots"]
    strains = [s["strain"] for s in snaps]
    by_strain = None not in strains and len(strains) > 1  # colour by strain; an image's one snapshot by region
    scale = Normalize(100 * min(strains), 100 * max(strains)) if by_strain else None
    cmap = colormaps["viridis"]
    for region, marker, filled in (("band", "o", True), ("host", "s", False), ("image", "^", True)):
        xs, ys, cs, zero = [], [], [], 0
        for snap in snaps:
            r = snap.get(region)
            if not r or not r.get("k_cells"):
                continue
            k = [float(np.trace(np.asarray(t))) / 3 / DARCY for t in r["k_cells"]]
            # a log axis has no place for k = 0 (cells without a percolating path): counted in the legend
            shown = [(x, y) for x, y in zip(r["porosity_cells"], k) if y > 0]
            zero += len(k) - len(shown)
            xs, ys = xs + [x for x, _ in shown], ys + [y for _, y in shown]
            cs += [100 * snap["strain"] if by_strain else 0.0] * len(shown)
            porosities += list(r["porosity_cells"])
        if not xs and not zero:
            continue
        label = f"{region} cells (LBM)" + (f", {zero} with k = 0 not shown" if zero else "")
        if not by_strain:
            colour = dict(color=COLOURS[region])
        elif filled:
            colour = dict(c=cs, cmap=cmap, norm=scale)
        else:  # hollow marks, their edge coloured by strain on the same scale
            colour = dict(facecolors="none", edgecolors=cmap(scale(cs)))
        points.append(ax.scatter(xs, ys, s=18, marker=marker, alpha=0.85, linewidths=0.9, label=label, **colour))
        drawn = drawn or bool(xs)
    d50 = results.get("d50")
    if d50 and porosities:
        n = np.linspace(max(0.05, min(porosities) - 0.03), min(0.9, max(porosities) + 0.03), 100)
        ax.plot(n, kozeny_carman(n, d50) / DARCY, "k-", lw=1, label=f"Kozeny-Carman (C = 180), d = d50 = {d50:.3g} m")
        drawn = True
    if drawn:  # only positive values are drawn; with none, a log axis would warn
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(LogLocator(subs=(2, 3, 5)))
        plain = FuncFormatter(lambda v, _: f"{v:,.0f}" if 1e3 <= v < 1e7 else f"{v:.3g}")  # not 1.2e+05
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
        ax.tick_params(axis="y", which="both", labelsize=7)
    if by_strain and points:
        bar = fig.colorbar(points[0], ax=ax)
        bar.set_label("shear strain [%]")
    ax.set_xlabel("cell porosity [-]")
    ax.set_ylabel("k = trace/3 [D]")
    ax.set_title("Cell permeability against porosity" + (", every snapshot" if by_strain else ""), fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)


"""``report.md`` from ``results.json``, and a self-contained ``report.html`` from the markdown."""

from __future__ import annotations

import fnmatch
import html
import re

import numpy as np

from multiscale import DARCY
from multiscale._checks import VOXEL_SIZE_MISMATCH, calibration_mismatch, edges_text
from multiscale.homogenize import ISOTROPIC_SAMPLING, isotropic_level
from multiscale.scene import STAGE_NAMES

__all__ = ["markdown_report", "html_report", "checks", "claim_verdicts"]


def _f(value, fmt: str = ".3g") -> str:
    return "–" if value is None else format(value, fmt)


def _k(value, limited: bool = False) -> str:
    """A permeability [D]; one the impermeable cells' floor sets is shown as the upper bound it is."""
    return "–" if value is None else f"≈0 (≤ {value:.4g})" if limited else f"{value:.4g}"


def _limits(entry: dict | None, key: str) -> list:
    return list((entry or {}).get(key) or [False] * 3)


#: The note under a table that shows a floor-set value (upscale.stage.floor_limited).
FLOOR_NOTE = ("≈0 (≤ k): no percolating path of cells carries the flow along that axis; the value is set by the "
              "floor given to impermeable cells (1e-9 of the field's largest eigenvalue, `floored_cells` and "
              "`floor_limited` in `upscale/upscale.json`) and goes to 0 with it: an upper bound.")


def _with_floor_note(lines: list[str]) -> list[str]:
    """A table's lines, then :data:`FLOOR_NOTE` where a value in it is floor-set, then a blank line."""
    return lines + (["", FLOOR_NOTE] if any("≈0 (≤" in line for line in lines) else []) + [""]


def _pair(a, b, fmt: str = ".3g") -> str:
    return f"{_f(a, fmt)} → {_f(b, fmt)}"


#: The checks' bounds, shared with scripts/reproduce_paper.py: the start of shear is isotropic when
#: |σxx/σzz − 1| and |σyy/σzz − 1| are at most ISOTROPY; k's anisotropy is "modest" (the paper's word)
#: when |k_normal / k_parallel − 1| is at most ANISOTROPY (our bound)
ISOTROPY = 0.05
ANISOTROPY = 0.25


def _isotropic(f: dict) -> bool:
    """Whether a fabric row's φ1 − φ3 lies within what as many isotropic normals give
    (:func:`multiscale.homogenize.isotropic_level`): there its axis and its jackknife error are the
    noise's (φ1 − φ3 is not smooth where the eigenvalues meet)."""
    return f["deviator"] < isotropic_level(f["contacts"])


def _fabric_text(f: dict) -> str:
    """phi_1 - phi_3 of a fabric row with its 95 % interval (where it has one, and is not isotropic)."""
    se = f.get("deviator_se")
    return f"{f['deviator']:.3f}" + ("" if se is None or _isotropic(f) else f" ± {_z95(f) * se:.3f}")


def _fabric_axis(f: dict) -> str:
    """The major axis's angle [°] of a fabric row, "–" where it is isotropic within its sampling."""
    return "–" if _isotropic(f) else f"{f['angle_xz_deg']:.0f}"


def _fabric_snapshots(results: dict) -> list[dict]:
    """The snapshot rows of ``results`` whose band and host both have a contact ``fabric``, in order."""
    return [s for s in results["snapshots"]
            if (s.get("band") or {}).get("fabric") and (s.get("host") or {}).get("fabric")]


def _z95(row: dict, key: str = "tiles") -> float:
    """The factor of a 95 % interval from a row's jackknife standard error over ``row[key]`` tiles:
    t(0.975, g - 1), the delete-one-group jackknife's (2.31 at 9 tiles, 1.98 at 100); 1.96 where the
    row does not say how many (a run made before topology 0.4.6)."""
    from scipy.stats import t

    tiles = row.get(key)
    return float(t.ppf(0.975, tiles - 1)) if tiles and tiles > 1 else 1.96


def _sign_verdict(value: float, se, z: float) -> bool | None:
    """True or False where ``value`` lies beyond its 95 % interval (``z`` standard errors ``se``) above
    or below 0, None within it or without an error."""
    if se is None:
        return None
    return True if value > z * se else False if value < -z * se else None


def _contrast_verdict(contrast: dict) -> bool | None:
    """Whether the band's φ1 − φ3 lies above (True) or below (False) the host's beyond the paired 95 %
    interval of ``fabric_band_minus_host``, None within it or without an error."""
    return _sign_verdict(contrast["difference"], contrast["se"], _z95(contrast))


def fabric_checks(results: dict) -> list[tuple[str, str, bool | None, str]]:
    """The paper's statements on the contact fabric, each ``(key, what, passed, measured)``.

    ``start``: isotropic at the start of shear (its section 2.1), where the first snapshot is at 0 %;
    ``band``: the band's fabric not isotropic at the last snapshot, and ``band_vs_host``: more
    anisotropic than the host's (the paper's abstract: "considerable anisotropy in the contact fabric
    is observed within the shear band"), judged on φ1 − φ3 of the load-bearing contacts' normals
    against what as many isotropic normals give (:func:`multiscale.homogenize.isotropic_level`) and
    against the paired jackknife interval of band − host (``fabric_band_minus_host``).

    Parameters
    ----------
    results : dict
        The ``results.json`` document.

    Returns
    -------
    list of tuple
        Empty where the run measured no fabric (no contacts, or a run made before the fabric).
        ``passed`` is None where an interval is missing (one tile) or holds 0.

    Examples
    --------
    >>> row = lambda d, m: {"deviator": d, "deviator_se": 0.002, "contacts": m, "tiles": 100, "angle_xz_deg": 140.0}
    >>> results = {"snapshots": [{"strain": 0.0, "specimen": {"fabric": row(0.001, 400000)}},
    ...                          {"strain": 0.12, "specimen": {}, "band": {"fabric": row(0.12, 26000)},
    ...                           "host": {"fabric": row(0.136, 260000)},
    ...                           "fabric_band_minus_host": {"difference": -0.016, "se": 0.002}}]}
    >>> [(key, ok) for key, what, ok, measured in fabric_checks(results)]
    [('start', True), ('band', True), ('band_vs_host', False)]
    """
    snaps = results["snapshots"]
    out = []
    start = (snaps[0].get("specimen") or {}).get("fabric")
    if start is not None and len(snaps) > 1 and snaps[0].get("strain") == 0:
        level = isotropic_level(start["contacts"])
        out.append(("start", "isotropic contact fabric at the start of shear (the paper's \"initial isotropic "
                    f"fabric\"): φ1 − φ3 below {ISOTROPIC_SAMPLING:g}/√M, what as many independent isotropic "
                    "normals exceed in 0.7 % of draws", bool(start["deviator"] < level),
                    f"specimen φ1 − φ3 = {start['deviator']:.4f} of {start['contacts']:,} contacts; "
                    f"{ISOTROPIC_SAMPLING:g}/√M = {level:.4f}"))
    last = snaps[-1]
    band = (last.get("band") or {}).get("fabric")
    if band is None:
        return out
    level, se = isotropic_level(band["contacts"]), band["deviator_se"]
    interval = (f"95 %, t interval of the jackknife over {band['tiles']} tiles" if se is not None
                else "no interval: one tile")
    out.append(("band", "the band's contact fabric not isotropic at the last snapshot: φ1 − φ3 above "
                f"{ISOTROPIC_SAMPLING:g}/√M beyond its 95 % interval",
                _sign_verdict(band["deviator"] - level, se, _z95(band)),
                f"φ1 − φ3 = {_fabric_text(band)} of {band['contacts']:,} contacts ({interval}), against "
                f"{ISOTROPIC_SAMPLING:g}/√M = {level:.4f}; major axis at {band['angle_xz_deg']:.0f}°, simple "
                "shear's compression axis at 135°"))
    contrast = last.get("fabric_band_minus_host")
    if contrast is not None:
        host = last["host"]["fabric"]
        out.append(("band_vs_host", "the band's contact fabric more anisotropic than the host's at the last "
                    "snapshot (our reading of the paper's \"considerable anisotropy ... within the shear band\")",
                    _contrast_verdict(contrast),
                    f"φ1 − φ3 band {band['deviator']:.3f}, host {host['deviator']:.3f}; band − host "
                    + _contrast_text(contrast)))
    return out


def _contrast_text(contrast: dict, named: bool = True) -> str:
    """band − host of φ1 − φ3 with its paired 95 % interval (``named``: and the interval's kind)."""
    se = contrast["se"]
    if se is None:
        return f"{contrast['difference']:+.3f}"
    return f"{contrast['difference']:+.3f} ± {_z95(contrast) * se:.3f}" + (" (95 %, paired jackknife)" if named else "")


def checks(results: dict) -> list[tuple[str, bool | None, str]]:
    """The shear-band expectations (issue 6's "done when"), each ``(what, passed, measured)``.

    Parameters
    ----------
    results : dict
        The ``results.json`` document (permeabilities in [darcy]).

    Returns
    -------
    list of tuple
        ``(what, passed, measured)``: the expectation (str), whether it holds (bool, or None where the
        cells' scatter leaves it open), the numbers it was judged on (str). Empty when the last
        snapshot has no band or no host.

    Examples
    --------
    The paper's last-snapshot permeabilities (band 900 and 823 D, host 480 and 460 D):

    >>> row = lambda normal, parallel: {"k_normal_darcy": normal, "k_parallel_darcy": parallel}
    >>> results = {"snapshots": [{"band": row(900.0, 823.0), "host": row(480.0, 460.0)}]}
    >>> for what, passed, measured in checks(results):
    ...     print(passed, measured)
    True normal 900 vs 480 D, parallel 823 vs 460 D
    True ratio 1.094; the paper's 1.094
    True ratio 1.043; the paper's 1.043

    A band-vs-host difference within the 95 % interval of the cells' scatter (where each region has
    two cells or more) is ``None``, not resolved.
    """
    snaps = results["snapshots"]
    last = snaps[-1]
    if not (last.get("band") and last.get("host")):
        return []
    v, out = claim_verdicts(results), []
    if "isotropic_start" in v:
        d = results["dem"]
        out.append((f"isotropic start of shear: |σxx/σzz − 1| and |σyy/σzz − 1| <= {ISOTROPY:g}", v["isotropic_start"][0],
                    f"K = {d['start_stress_ratio_xx_zz']:.3f}, {d['start_stress_ratio_yy_zz']:.3f}"))
    out += [(what, ok, measured) for _, what, ok, measured in fabric_checks(results)]
    if "cheeger_below_1" in v:
        big = results["cheeger"]["by_size"][-1]
        out.append(("Cheeger quotient below 1 in and out of the band (largest boxes; in the band the largest within it)",
                    v["cheeger_below_1"][0],
                    f"side {big['edge_d50']:g} d50: band {big['band_mean']:.3f}, host {big['host_mean']:.3f}"
                    + v["cheeger_below_1"][1]))
        out.append(("Cheeger quotient lower in the band at every box size", *v["cheeger_band_lower"]))
    if "band_dilates_more" in v:
        db, dh = (last[r]["porosity"] - snaps[0][r]["porosity"] for r in ("band", "host"))
        ok, spread = v["band_dilates_more"]
        out.append(("the band dilates more than the host", ok, f"porosity change band {db:+.4f}, host {dh:+.4f}{spread}"))
        out += _euler_checks(results, v)
    if "k_normal_band_above_host" in v:
        b, h = last["band"], last["host"]
        (normal, ns), (parallel, ps) = v["k_normal_band_above_host"], v["k_parallel_band_above_host"]
        ok = False if False in (normal, parallel) else True if (normal, parallel) == (True, True) else None
        out.append(("k in the band exceeds k in the host (last snapshot, normal and parallel)", ok,
                    f"normal {b['k_normal_darcy']:.4g} vs {h['k_normal_darcy']:.4g} D{ns}, "
                    f"parallel {b['k_parallel_darcy']:.4g} vs {h['k_parallel_darcy']:.4g} D{ps}"))
        for region in ("band", "host"):
            out.append((f"|k_normal / k_parallel - 1| <= {ANISOTROPY:g} in the {region}", *v[f"anisotropy_{region}"]))
    return out


def claim_verdicts(results: dict) -> dict[str, tuple[bool | None, str]]:
    """The paper's claims on band and host, each judged once, for the report's :func:`checks` and the
    paper record (``scripts/reproduce_paper.py``), so that the two cannot disagree.

    Parameters
    ----------
    results : dict
        The ``results.json`` document (permeabilities in [darcy]).

    Returns
    -------
    dict
        ``key: (passed, text)``, each key only where its numbers were measured: ``isotropic_start``
        (K within ``ISOTROPY`` of 1), ``band_dilates_more`` (band − host of the porosity change, over
        the cells' 95 % Welch interval), ``chi_<measure>_<region>`` (``euler`` or ``euler_exact``; the
        band's χ rises, the host's falls, over the 95 % t interval of the cells' paired change),
        ``k_normal_band_above_host``, ``k_parallel_band_above_host`` (the last snapshot, Welch),
        ``anisotropy_<region>`` (k_normal / k_parallel within ``ANISOTROPY`` of 1), ``cheeger_below_1``
        (the host's mean at the largest boxes, the band's there or, where those are wider than the band,
        at the largest side within it; open where neither region is below 1 at that side) and ``cheeger_band_lower`` (at every box size).
        ``passed`` is None where the cells' scatter leaves the claim open; ``text`` is the interval's
        (or the Cheeger rows') text to append to the numbers, '' where there is none.

    Examples
    --------
    >>> row = lambda normal, parallel: {"k_normal_darcy": normal, "k_parallel_darcy": parallel}
    >>> claim_verdicts({"snapshots": [{"band": row(900.0, 823.0), "host": row(480.0, 460.0)}]})["anisotropy_band"]
    (True, "ratio 1.094; the paper's 1.094")
    """
    from multiscale.report import PAPER

    snaps = results["snapshots"]
    first, last = snaps[0], snaps[-1]
    if not (last.get("band") and last.get("host")):
        return {}
    out = {}
    d = results.get("dem")
    if d:
        out["isotropic_start"] = (max(abs(d["start_stress_ratio_xx_zz"] - 1), abs(d["start_stress_ratio_yy_zz"] - 1))
                                  <= ISOTROPY, "")
    c = results.get("cheeger")
    if c and c["by_size"]:
        out["cheeger_below_1"] = _cheeger_below_1(results, c["by_size"])
        out["cheeger_band_lower"] = (c["band_below_host_at_every_size"],
                                     f"{sum(bool(r['band_below_host']) for r in c['by_size'])} of {len(c['by_size'])} "
                                     f"sizes{_resolved_sizes(c['by_size'])}")
    if len(snaps) > 1:
        db, dh = (last[r]["porosity"] - first[r]["porosity"] for r in ("band", "host"))
        out["band_dilates_more"] = _above(db - dh, _cell_changes(first["band"], last["band"]),
                                          _cell_changes(first["host"], last["host"]))
        for key in ("euler", "euler_exact"):
            if last["band"].get(f"{key}_mean") is None or first["band"].get(f"{key}_mean") is None:
                continue
            for region, sign in (("band", 1), ("host", -1)):
                a, b = first[region][f"{key}_mean"], last[region][f"{key}_mean"]
                out[f"chi_{key}_{region}"] = _trend(first[region].get(f"{key}_cells"),
                                                    last[region].get(f"{key}_cells"), sign, sign * (b - a) > 0)
    if last["band"].get("k_normal_darcy") is not None and last["host"].get("k_normal_darcy") is not None:
        for key, axis in (("k_normal", 2), ("k_parallel", 0)):
            out[f"{key}_band_above_host"] = _above(last["band"][f"{key}_darcy"] - last["host"][f"{key}_darcy"],
                                                   _cell_k(last["band"], axis), _cell_k(last["host"], axis))
        for region in ("band", "host"):
            r = last[region]
            ratio = r["k_normal_darcy"] / r["k_parallel_darcy"]
            paper = PAPER["k_normal_darcy"][region] / PAPER["k_parallel_darcy"][region]
            out[f"anisotropy_{region}"] = (abs(ratio - 1) <= ANISOTROPY, f"ratio {ratio:.3f}; the paper's {paper:.3f}")
    return out


def _cheeger_below_1(results: dict, by_size: list) -> tuple[bool | None, str]:
    """The paper's "below one inside and outside the band". The host's mean is judged at the largest
    boxes; the band's there too unless those are wider than the band (a band box wider than the band
    holds host grains too), then at the largest side within it. Open (None) where no side fits in the
    band, or where at that side neither region's mean is below 1 (boxes too small for the quotient
    to fall below 1 anywhere, not a property of the band)."""
    below = lambda value: None if value is None else value < 1  # noqa: E731 - a size without samples: open
    big = by_size[-1]
    band, d50 = results.get("band"), results.get("d50")
    thick = band.get("thickness") if band else None
    inside = [r for r in by_size if r["edge_d50"] * d50 <= thick] if thick and d50 else by_size
    host_ok = below(big["host_mean"])
    if inside and inside[-1] is big:
        band_ok, text = below(big["band_mean"]), ""
    elif not inside:
        band_ok, text = None, f"; no box side within the band's {thick / d50:.3g} d50: open"
    else:
        r = inside[-1]
        band_ok = below(r["band_mean"])
        if band_ok is False:  # failed where the host is below 1 at that size; else the size is too small
            band_ok = False if below(r["host_mean"]) else None
        text = (f"; side {r['edge_d50']:g} d50, the largest within the band's {thick / d50:.3g} d50: band "
                f"{_f(r['band_mean'], '.3f')}, host {_f(r['host_mean'], '.3f')}"
                + (": neither below 1 at that size, open" if band_ok is None else ""))
    return (False if False in (host_ok, band_ok) else None if None in (host_ok, band_ok) else True), text


def _cell_changes(first: dict, last: dict) -> list:
    """Each cell's porosity change (the same boxes in every snapshot), or [] where not recorded."""
    a, b = first.get("porosity_cells"), last.get("porosity_cells")
    return [y - x for x, y in zip(a, b)] if a and b and len(a) == len(b) else []


def _cell_k(region: dict, axis: int) -> list:
    """The region's cells' LBM k along ``axis`` [D] (their scatter), or [] where not recorded."""
    return [k[axis][axis] / DARCY for k in region.get("k_cells") or []]


def _above(difference: float, band: list, host: list) -> tuple[bool | None, str]:
    """Whether ``difference`` (band minus host) is positive beyond the cells' scatter: the half-width of
    the 95 % Welch t interval of a difference of two means, t(0.975, nu) sqrt(s_b^2 / n_b + s_h^2 / n_h)
    with the Welch-Satterthwaite degrees of freedom nu, from the cells' values (Welch 1947). None when
    the difference lies within it (two cells a side barely tell a band from its host: nu near 2, t near
    4.3); a plain sign where a region has fewer than two cells. Returns the verdict and the margin's text.

    >>> _above(0.02, [0.05, 0.07], [0.03, 0.05])
    (None, '; band − host +0.02 ± 0.061 (95 % Welch interval of the cells), not resolved')
    >>> _above(0.02, [0.05, 0.051, 0.052], [0.03, 0.031, 0.029])[0]
    True
    """
    from scipy.stats import t

    if len(band) < 2 or len(host) < 2:
        return difference > 0, ""
    vb, vh = np.var(band, ddof=1) / len(band), np.var(host, ddof=1) / len(host)
    if vb + vh == 0:  # identical cells a side: no scatter, the sign decides
        return difference > 0, ""
    nu = (vb + vh) ** 2 / (vb**2 / (len(band) - 1) + vh**2 / (len(host) - 1))
    margin = float(t.ppf(0.975, nu) * np.sqrt(vb + vh))
    verdict = True if difference > margin else False if difference < -margin else None
    return verdict, (f"; band − host {difference:+.3g} ± {margin:.2g} (95 % Welch interval of the cells)"
                     + (", not resolved" if verdict is None else ""))


def _trend(first: list | None, last: list | None, sign: int, plain: bool) -> tuple[bool | None, str]:
    """Whether the cells' paired change (``last - first``, the same boxes in both snapshots) has the sign
    ``sign`` beyond the 95 % t interval of its mean, mean ± t(0.975, n - 1) s / sqrt(n). None within it;
    ``plain`` (the regions' means compared) where fewer than two cells are paired. Returns the verdict and
    the interval's text.

    >>> _trend([-10.0, -12.0, -11.0], [-5.0, -6.0, -8.0], 1, True)
    (True, '; cells +4.67 ± 3.8 (95 % t interval of the paired change, 3 cells)')
    """
    from scipy.stats import t

    change = [b - a for a, b in zip(first or [], last or [])] if first and last and len(first) == len(last) else []
    if len(change) < 2:
        return plain, ""
    mean, margin = float(np.mean(change)), float(t.ppf(0.975, len(change) - 1) * np.std(change, ddof=1)
                                                 / np.sqrt(len(change)))
    verdict = True if sign * mean > margin else False if sign * mean < -margin else None
    return verdict, (f"; cells {mean:+.3g} ± {margin:.2g} (95 % t interval of the paired change, {len(change)} cells)"
                     + (", not resolved" if verdict is None else ""))


def _euler_checks(results: dict, verdicts: dict) -> list:
    """The paper's χ claims (band χ rises, host χ falls with strain), on the voxel χ at its resolution (the
    paper's measure) and on the exact χ of the box minus the balls (no resolution), as
    :func:`claim_verdicts` judged them."""
    first, last = results["snapshots"][0], results["snapshots"][-1]
    vox = _f(results.get("euler_voxels_per_d50"), ".3g")
    out = []
    for key, measure in (("euler", f"voxel χ at {vox} voxels per d50, the paper's measure"),
                         ("euler_exact", "exact χ of the box minus the balls, no voxels")):
        for region, word in (("band", "rises"), ("host", "falls")):
            if f"chi_{key}_{region}" in verdicts:
                ok, spread = verdicts[f"chi_{key}_{region}"]
                out.append((f"χ {word} with strain in the {region} (the paper's claim; {measure})", ok,
                            f"{first[region][f'{key}_mean']:.4g} → {last[region][f'{key}_mean']:.4g}{spread}"))
    return out


#: What each figure shows, by file name pattern, the first that matches (a line under the figure; the
#: figures as the stages draw them now: a run's older DEM or LBM stage keeps its older figures).
CAPTIONS = {
    "stress_dilatancy.png": "the stress ratio τ/σn at the platens and the volumetric strain against shear strain; "
                            "dotted lines mark the snapshots.",
    "rotation_*.png": "each grain's rotation |∫ω dt| since the shear began, on the sections of the grains that the "
                      "mid-plane normal to x cuts (to scale, one colour scale for the maps; the bar's arrow: "
                      "grains beyond its top); dashed, the band of the last snapshot (the paper's Fig. 2).",
    "cheeger_*.png": "the Cheeger quotient |∂A|/|A| of each sampled box against its grains; lines join each box "
                     "size's mean, the band's labelled with the box side in d50 and hollow where the box is wider "
                     "than the band (the paper's Fig. 3).",
    "streamlines_band.png": "the speed and the in-plane streamlines on three mid-slices of the band's cell of "
                            "median porosity at the last snapshot, flow driven along x; band and host share one colour "
                            "scale (the paper's Fig. 4).",
    "streamlines_host.png": "the same for the host's cell of median porosity (band and host share one colour scale).",
    "streamlines_*.png": "the speed and the in-plane streamlines on three mid-slices of one cell, flow driven along x, "
                         "the cells shown on one colour scale.",
    "evolution.png": "porosity, Euler characteristic and FEM k of band and host against shear strain; bars span each "
                     "region's cells (least to largest, LBM k for the cells), open diamonds are the paper's values "
                     "(k as k / d50²; its χ on voxels of a resolution it does not give, of 4-d50 cells: shown "
                     "beside cells of that size only).",
    "fabric.png": "the contact fabric of band and host against shear strain: φ1 − φ3 of the load-bearing contacts' "
                  "normals with its 95 % interval (dashed: the strong network's) and the level isotropic sampling "
                  "reaches, the major axis's angle "
                  "in the x-z plane (135°: simple shear's compression axis), and the coordination number.",
    "k_vs_porosity.png": "every cell's k (trace/3, LBM) against its porosity (coloured by shear strain where there "
                         "are snapshots), with Kozeny–Carman.",
}

#: The paper's grain diameter under the 1 mm = 1 d50 reading [m]: its darcy values become k / d50^2 with it.
PAPER_D50 = 1e-3


def _paper_reading(results: dict) -> list[str]:
    from multiscale.report import PAPER
    from multiscale.upscale import kozeny_carman

    # the grain size at which Kozeny-Carman gives the paper's band k at its band porosity
    kc_unit = float(kozeny_carman(PAPER["porosity"]["band"][1], 1.0))
    implied = np.sqrt(PAPER["k_normal_darcy"]["band"] * DARCY / kc_unit)
    d50 = results.get("d50")
    cell = f"{results['cell_size'] / d50:.3g} d50" if d50 else "–"
    vox = results.get("euler_voxels_per_d50")
    lines = [
        "## How the paper's lengths are read: 1 mm of the paper = 1 d50",
        "",
        f"The paper gives d50 = {PAPER['d50_mm']:g} mm *and* unit cells of {PAPER['cell_size_mm']:g} mm, which cannot "
        "both hold; every other number of it is consistent when its millimetre is one grain diameter:",
        "",
        "| the paper | read as | here |",
        "| --- | --- | --- |",
        f"| unit cells of 4 mm × 4 mm × 4 mm | cubes of 4 d50 | {cell} |",
        "| Cheeger boxes of 1 – 512 mm³ | cubes of side 1 – 8 d50 | side 1 – "
        f"{_f((results.get('cheeger') or {}).get('largest_box_edge_d50'), '.3g')} d50 |",
        f"| k in darcy ({PAPER['k_normal_darcy']['band']:g} D in the band) | grains of 1 mm (Kozeny–Carman, C = 180, "
        f"gives it at porosity {PAPER['porosity']['band'][1]} for d = {implied * 1e3:.2f} mm) | compared as k / d50², "
        "the paper's at d50 = 1 mm |",
        f"| Euler characteristic χ | a voxel count: depends on the resolution | {_f(vox, '.3g')} voxels per d50 |",
        "",
    ]
    return lines


def _cheeger_lines(results: dict) -> list[str]:
    """The paper's Fig. 3 read size by size: where the band's and the host's mean fall below 1."""
    c = results.get("cheeger")
    if not c:
        return []

    def below(region: str) -> str:
        hit = c[f"{region}_below_one"]
        return (f"from boxes of side {hit['edge_d50']:g} d50 (about {hit['grains_mean']:.0f} grains) up" if hit
                else "at no box size")

    tiled = _by_tiles(c["by_size"])
    lines = [f"## Cheeger quotient of the contact network ({100 * c['strain']:g} % shear strain, the paper's Fig. 3)", "",
             f"The mean quotient |∂A|/|A| is below 1 in the band {below('band')}, and in the host {below('host')} "
             f"(paper: below 1 in and out of the band). The band's mean is below the host's at "
             f"{sum(bool(r['band_below_host']) for r in c['by_size'])} of {len(c['by_size'])} box sizes "
             "(paper: consistently lower inside the band)." + _band_width_note(results), "",
             "| box side [d50] | grains, band | quotient, band | grains, host | quotient, host | band < host |"
             + (" tiles |" if tiled else ""), "| --- | --- | --- | --- | --- | --- |" + (" --- |" if tiled else "")]
    for r in c["by_size"]:
        lines.append(f"| {r['edge_d50']:g} | {_f(r['band_grains_mean'], '.1f')} | {_quotient(r, 'band')} | "
                     f"{_f(r['host_grains_mean'], '.1f')} | {_quotient(r, 'host')} | {_below_host(r)} |"
                     + (f" {r.get('tiles', '–')} |" if tiled else ""))
    if tiled:
        lines += ["", "± : 95 % of the mean, the t interval of a delete-one-tile jackknife over the x-y tiles of side "
                  "max(one cell edge, the box side) that hold a box centre (band < host: the difference's, the same "
                  "tile left out of both): the error of the mean as a value of the material, from the specimen's "
                  "finite extent, as if its tiles were independent (boxes near a tile's border overlap the next "
                  "tile's, so if anything it is low). The Monte Carlo error of the boxes alone, which treats "
                  "overlapping boxes as independent and which more boxes would shrink to 0, is "
                  f"{_mc_share(c['by_size'])} of it for band − host."]
    elif any(r.get("band_se") is not None for r in c["by_size"]):
        lines += ["", "± : 95 % of the mean over the sampled boxes, the Monte Carlo error of sampling this specimen's "
                  "boxes: not the spread between specimens, which it leaves out."]
    return lines + [""]


def _mc_share(by_size: list) -> str:
    """The range over box sizes of the sampling's error of band − host against the tiles' jackknife's."""
    shares = [np.hypot(r["band_se"], r["host_se"]) / r["band_minus_host_se_tiles"] for r in by_size
              if r.get("band_minus_host_se_tiles") and r.get("band_se") is not None and r.get("host_se") is not None]
    return f"{min(shares):.2f}–{max(shares):.2f}×" if shares else "–"


def _by_tiles(by_size: list) -> bool:
    """Whether the rows carry the tiles' jackknife (topology 0.4.6 on): the intervals are then its."""
    return any(r.get("band_minus_host_se_tiles") is not None for r in by_size)


def _resolved_sizes(by_size: list) -> str:
    """", k beyond the 95 % interval": the box sizes where the band lies below the host beyond the
    interval :func:`_cheeger_resolved` judges on, or nothing where no errors are recorded."""
    if not any(r.get("band_se") is not None for r in by_size):
        return ""
    beyond = sum(bool(r["band_below_host"]) and _cheeger_resolved(r) is True for r in by_size)
    whose = "the tiles'" if _by_tiles(by_size) else "the sampling's"
    return f", {beyond} beyond {whose} 95 % interval"


def _quotient(row: dict, region: str) -> str:
    """A region's mean Cheeger quotient at one box size, with its 95 % interval where recorded: the tiles'
    jackknife's (t with g - 1 degrees of freedom for the g tiles the region has boxes in), else the
    sampling's."""
    tiles, se = row.get(f"{region}_se_tiles"), row.get(f"{region}_se")
    z = _z95(row, f"{region}_tiles" if f"{region}_tiles" in row else "tiles")  # its own tiles from topology 0.4.7
    margin = z * tiles if tiles is not None else None if se is None else 1.96 * se
    return _f(row[f"{region}_mean"]) + ("" if margin is None else f" ± {margin:.2g}")


def _cheeger_resolved(row: dict) -> bool | None:
    """Whether band and host differ at one box size beyond the 95 % interval of the difference of their
    means: the t interval of its delete-one-tile jackknife (the same tile left out of both) where
    recorded, else the two sampling errors combined (the regions' boxes are drawn independently); None
    without errors."""
    if row["band_below_host"] is None:
        return None
    difference = abs(row["band_mean"] - row["host_mean"])
    if row.get("band_minus_host_se_tiles") is not None:
        return bool(difference > _z95(row) * row["band_minus_host_se_tiles"])
    if row.get("band_se") is None or row.get("host_se") is None:
        return None
    return bool(difference > 1.96 * float(np.hypot(row["band_se"], row["host_se"])))


def _below_host(row: dict) -> str:
    """Whether the band's mean lies below the host's at one box size, and whether beyond the 95 %
    interval of the difference (:func:`_cheeger_resolved`)."""
    if row["band_below_host"] is None:
        return "–"
    word = "yes" if row["band_below_host"] else "no"
    resolved = _cheeger_resolved(row)
    return word if resolved is None else f"{word}, {'beyond 95 % (resolved)' if resolved else 'within 95 % (not resolved)'}"


def _band_width_note(results: dict) -> str:
    """The band's thickness in d50 against the boxes: a box wider than the band reaches into the host."""
    band, d50 = results.get("band"), results.get("d50")
    if not band or not d50:
        return ""
    return (f" The band is {band['thickness'] / d50:.3g} d50 thick: band boxes of a larger side reach into the host, "
            "so only the smaller sizes compare the band's network with the host's.")


def _dem_lines(d: dict | None) -> list[str]:
    if not d:
        return []
    check = "within" if d["porosity_matches_target"] else "**outside**"
    return ["## DEM", "",
            f"- isotropic start: the packing carries {d['packing_pressure'] / 1e3:.4g} kPa isotropically; at the start "
            f"of shear K = σxx/σzz = {d['start_stress_ratio_xx_zz']:.3f}, σyy/σzz = {d['start_stress_ratio_yy_zz']:.3f}",
            f"- stress ratio τ/σn at the platens: peak {d['peak_stress_ratio']:.3f}, mean over the last quarter of the "
            f"shear {d['residual_stress_ratio']:.3f} (a residual value only where the curve has levelled); final "
            f"volumetric strain {100 * d['final_volumetric_strain']:+.2f} % (dilation > 0)",
            f"- porosity {d['consolidated_porosity']:.4f} from the isotropic compaction: {check} ±"
            f"{d['porosity_tolerance']:g} of loading.target_porosity = {d['target_porosity']:g} (a check, not a target)",
            f"- steps: " + ", ".join(f"{k} {v:,}" for k, v in d["steps"].items())
            + f"; {d['particle_steps_per_s_per_core'] / 1e6:.2f} million particle-steps per second per core", ""]


_WALLS = {"interpolated": "at the sub-voxel grain surface (interpolated bounce-back)",
          "halfway": "on the voxel staircase (halfway bounce-back)"}


def _calibration_text(stated, voxel_size: float) -> str:
    """The file's own voxel calibration beside the scene's ``voxel_size`` [m], or nothing where it states none."""
    found = calibration_mismatch(stated, voxel_size)
    if found is None:
        return ""
    k_factor, differs, cubic = found
    text = edges_text(stated)
    out = f" The file's calibration states voxel edges of {text} m (x, y, z)"
    out += (f", not the scene's voxel_size, which the run uses: with the file's edges k would be {k_factor:.3g} times "
            "as large" if differs else f", the scene's voxel_size within {VOXEL_SIZE_MISMATCH * 100:g} %")
    return out + ("; its voxels are not cubes, and the run takes them as cubes." if not cubic else ".")


def _header_lines(results: dict) -> list[str]:
    sc = results["scene"]
    lines = [f"# multiscale report: scene `{sc['name']}`", "",
             f"Source: **{sc['source']}**; scene hash `{sc['hash'][:12]}`; d50 = {_f(results['d50'], '.4g')} m; "
             f"unit cell {results['cell_size']:.4g} m; voxel {results['voxel_size']:.4g} m"
             + (f"; LBM walls {_WALLS[results['lbm_walls']]}" if results.get("lbm_walls") else "")
             + (f", TRT tau {results['lbm_tau']:g}, tol {results['lbm_tol']:g}" if results.get("lbm_tau") else "")
             + ".", ""]
    if results.get("image"):
        im = results["image"]
        lines += [f"Image: {' x '.join(map(str, im['image_shape']))} voxels, porosity {im['image_porosity']:.4f}; "
                  f"{' x '.join(map(str, im['grid']))} cells of {im['voxels_per_cell']} voxels "
                  "(k_n is k_zz, k_p is k_xx)." + _calibration_text(im.get("file_voxel_size"), results["voxel_size"]),
                  ""]
    band = results["band"]
    if band:
        gap = band.get("nearest_host_cell")
        widths = None if gap is None else f"{gap / band['thickness']:.3g}"
        d50 = results.get("d50")
        lines += [f"Shear band: centre z = {band['center']:.4g} m, thickness {band['thickness']:.4g} m"
                  + (f" ({band['center'] / d50:.3g} d50, {band['thickness'] / d50:.3g} d50 thick)" if d50 else "")
                  + (f", rotation contrast {band['contrast']:.3g} (the rotation profile's peak over its median)"
                     if band.get("contrast") else " (given)")
                  + ("" if gap is None else f"; the nearest host cell {gap:.3g} m from the band's edge"
                     + (" (it borders the band, `analysis.host_gap` = 0)" if gap < 1e-9 * band["thickness"] else
                        f" ({widths} band thickness{'' if widths == '1' else 'es'}; `analysis.host_gap` sets the "
                        "least)"))
                  + ".", ""]
        if band.get("localisation"):
            lines += [_localisation_text(band["localisation"], band, results["d50"]), ""]
    return lines


def _localisation_text(loc: dict, band: dict, d50: float | None) -> str:
    """Where the grains sheared and dilated against the rotation band (``band.localisation``)."""
    unit, scale = ("d50", d50) if d50 else ("m", 1.0)
    where = lambda b: f"z = {b['center'] / scale:.2f} {unit}, {b['thickness'] / scale:.2f} {unit} thick"  # noqa: E731
    bands = [f"the {name} band at {where(b)}, over {100 * b['covers']:.0f} % of the rotation band"
             for name, b in (("shear-strain", loc["shear_strain_band"]), ("dilation", loc["dilation_band"]))]
    rise = "" if loc["rise_share"] is None else f" and {100 * loc['rise_share']:.0f} % of the rise"
    return (f"Where the grains sheared and dilated from {100 * loc['strains'][0]:g} % to {100 * loc['strains'][1]:g} % "
            f"(their displacements in the rotation profile's slabs, each band by the rotations' rule; the rotation "
            f"band at {where(band)}): {bands[0]}; {bands[1]}. Across the rotation band, "
            f"{100 * loc['shear_share']:.0f} % of the shear displacement{rise} from the lowest slab to the highest, "
            f"the band being {100 * loc['height_share']:.0f} % of that span.")


def _kc_shape(porosity: float) -> float:
    """Kozeny–Carman's porosity dependence φ³/(1 − φ)² (k at a fixed grain size scales with it)."""
    return porosity**3 / (1 - porosity) ** 2


def _beside_paper_lines(results: dict) -> list[str]:
    """The paper's section 3 beside ours, the reading of its lengths, Fig. 3 size by size, the checks."""
    from multiscale.report import PAPER

    first, last = results["snapshots"][0], results["snapshots"][-1]
    reading = _paper_reading(results)
    d50 = results["d50"]
    per_d50 = lambda k: _f(None if k is None else k * DARCY / d50**2)  # noqa: E731
    vox = _f(results.get("euler_voxels_per_d50"), ".3g")
    cell = f"{results['cell_size'] / d50:.3g} d50"  # χ counts grow with a cell's volume
    lines = ["## Beside the paper", "",
             "| quantity | paper, band | ours, band | paper, host | ours, host |", "| --- | --- | --- | --- | --- |"]
    for key, label, fmt in (("porosity", "porosity, first → last snapshot", ".3f"),
                            ("euler_mean", f"Euler characteristic (cell mean, {vox} voxels per d50, cells of {cell} "
                                           "against the paper's 4 d50), first → last", ".4g"),
                            ("euler_exact_mean", "Euler characteristic, exact (box minus the balls), first → last",
                             ".4g")):
        if last["band"].get(key) is None:
            continue
        p = PAPER.get(key, {"band": (None, None), "host": (None, None)})
        lines.append(f"| {label} | {_pair(*p['band'], fmt)} | {_pair(first['band'][key], last['band'][key], fmt)} | "
                     f"{_pair(*p['host'], fmt)} | {_pair(first['host'][key], last['host'][key], fmt)} |")
    for key, label, axis in (("k_normal_darcy", "k normal to the band [D], last", 2),
                             ("k_parallel_darcy", "k parallel (shear direction) [D], last", 0)):
        p = PAPER[key]
        limited = {r: _limits(last[r].get("k_floor_limited"), "fem")[axis] for r in ("band", "host")}
        ours = {r: "≈0" if limited[r] else per_d50(last[r][key]) for r in ("band", "host")}
        lines.append(f"| {label} | {p['band']:g} | {_k(last['band'][key], limited['band'])} | {p['host']:g} | "
                     f"{_k(last['host'][key], limited['host'])} |")
        lines.append(f"| {label.split(' [')[0]} / d50², last | {p['band'] * DARCY / PAPER_D50**2:.3g} | "
                     f"{ours['band']} | {p['host'] * DARCY / PAPER_D50**2:.3g} | {ours['host']} |")
        moved = {r: None if last[r][key] is None else
                 last[r][key] * _kc_shape(PAPER["porosity"][r][1]) / _kc_shape(last[r]["porosity"])
                 for r in ("band", "host")}
        matched = {r: "≈0" if limited[r] else per_d50(moved[r]) for r in ("band", "host")}
        lines.append(f"| {label.split(' [')[0]} / d50², last, ours at the paper's porosity (Kozeny–Carman "
                     f"φ³/(1 − φ)²) | {p['band'] * DARCY / PAPER_D50**2:.3g} | {matched['band']} | "
                     f"{p['host'] * DARCY / PAPER_D50**2:.3g} | {matched['host']} |")
    lines.append(f"| Cheeger quotient of sampled boxes, last: mean over all sizes (largest boxes) | < 1, lower | "
                 f"{_f(last['band']['cheeger_mean'])} ({_f(last['band'].get('cheeger_largest_boxes'))}) | < 1 | "
                 f"{_f(last['host']['cheeger_mean'])} ({_f(last['host'].get('cheeger_largest_boxes'))}) |")
    lines = _with_floor_note(lines) + reading + _cheeger_lines(results)
    verdicts = checks(results)
    if verdicts:
        lines += ["## Checks", ""]
        word = {True: "PASS", False: "FAIL", None: "NOT RESOLVED"}
        lines += [f"- {word[ok]}: {what} ({measured})" for what, ok, measured in verdicts]
        lines.append("")
    return lines


def _snapshot_lines(results: dict, regions: list[str]) -> list[str]:
    snaps = results["snapshots"]
    unconverged = [f"{100 * s['strain']:g} % {r}" if s["strain"] is not None else r for s in snaps
                   for r in ("band", "host", "image") if s.get(r) and s[r].get("lbm_converged") is False]
    lines = []
    if unconverged:
        lines += [f"**Warning:** LBM cells did not converge to `analysis.lbm_tol` within max_steps in: "
                  f"{', '.join(unconverged)} (per cell in `lbm/lbm.json`).", ""]
    head = ["strain", "τxz / −σzz (Love–Weber)"] + [f"{q} {r}" for r in regions for q in ("porosity", "χ (voxel)", "χ (exact)",
                                                                              "Cheeger", "k_n [D]", "k_p [D]")]
    head.append("specimen k_eff diag [D]")
    lines += ["## Snapshots", "", "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for s in snaps:
        strain = "–" if s["strain"] is None else f"{100 * s['strain']:g} %"
        if s.get("measured_strain") is not None and s["strain"] > 0:  # the deck's own γ beside the nominal strain
            strain += f" (γ {s['measured_strain']:.4f})"
        cells = [strain, _f(s["stress_ratio"])]
        for r in regions:
            x = s[r]
            fem = _limits(x.get("k_floor_limited"), "fem")
            cells += [_f(x["porosity"], ".4f"), _f(x["euler_mean"], ".4g"), _f(x.get("euler_exact_mean"), ".4g"),
                      _f(x["cheeger_mean"]), _k(x["k_normal_darcy"], fem[2]), _k(x["k_parallel_darcy"], fem[0])]
        k, limited = s["specimen"]["k_eff_darcy"], _limits(s["specimen"], "floor_limited")
        cells.append("–" if k is None else ", ".join(_k(k[i][i], limited[i]) for i in range(3)))
        lines.append("| " + " | ".join(cells) + " |")
    return _with_floor_note(lines)


def _fabric_lines(results: dict) -> list[str]:
    """The contact fabric of the band and the host at every snapshot, and their difference at the last."""
    snaps = _fabric_snapshots(results)
    if not snaps:
        return []
    lines = ["## Contact fabric", "",
             "Satake's tensor φ = ⟨n ⊗ n⟩ of the load-bearing contacts' normals in the slabs of the band and the host "
             "(a contact in the slab of its contact point, the platens' layers of one d50 left out: the slabs of the "
             "Love–Weber stresses; the band's slab is the last snapshot's, the same at every strain). φ1 − φ3 is its "
             "largest less its smallest eigenvalue (0: isotropic, 1: every normal along one line; Thornton 2000), ± "
             "its 95 % interval (the t interval of a jackknife over x–y tiles of one cell edge, g − 1 degrees of "
             "freedom for g tiles; band − host: the same tiles left out of both); the major axis is given by its angle "
             "from the shear direction x towards z (135°: the compression axis of simple shear). Where φ1 − φ3 lies "
             "within what as many isotropic normals give, its axis and interval are the noise's: –; a slab with under "
             "two load-bearing contacts has no fabric: –. Z is the load-bearing contacts per grain centred in the slab "
             "(rattlers included as 0, contacts with platen grains counted); the strong network is the contacts "
             "whose normal force exceeds the slab's mean (Radjai et al. 1998).", "",
             "| strain | φ1 − φ3, band | φ1 − φ3, host | band − host | major axis, band / host [°] | Z, band / host | "
             "φ1 − φ3 of the strong network, band / host |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for s in results["snapshots"]:  # a slab without a fabric shows "–" (both without: no row)
        b, h = ((s.get(r) or {}).get("fabric") for r in ("band", "host"))
        if b is None and h is None:
            continue
        strong = " / ".join(_fabric_text(f["strong"]) if f and f.get("strong") else "–" for f in (b, h))
        contrast = s.get("fabric_band_minus_host")
        phi, axis, z = ([fn(f) if f else "–" for f in (b, h)] for fn in
                        (_fabric_text, _fabric_axis, lambda f: _f(f["coordination"], ".3f")))
        lines.append(f"| {100 * s['strain']:g} % | {phi[0]} | {phi[1]} | "
                     f"{_contrast_text(contrast, named=False) if contrast else '–'} | {axis[0]} / {axis[1]} | "
                     f"{z[0]} / {z[1]} | {strong} |")
    contrast = snaps[-1].get("fabric_band_minus_host")
    text = ""
    if contrast is not None:
        word = {True: "more", False: "less", None: None}[_contrast_verdict(contrast)]
        text = (f"At the last snapshot band − host {_contrast_text(contrast)}: "
                + (f"the band's fabric is {word} anisotropic than the host's" if word else "not resolved") + "; ")
    peak = max(snaps, key=lambda s: s["band"]["fabric"]["deviator"])
    top, there = peak["band"]["fabric"]["deviator"], peak["host"]["fabric"]["deviator"]
    lines += ["", f"{text}the band's φ1 − φ3 is largest at {100 * peak['strain']:g} % strain ({top:.3f}; the host's "
              f"there {there:.3f}).", ""]
    return lines + _stress_fabric_lines(snaps)


#: The columns of the stress-fabric table: each tensor and the factor of its share of τ/p = −s′xz/p
STRESS_SHARES = (("measured", 1.0), ("contact", 0.4), ("normal", 0.4), ("tangential", 0.6), ("predicted", 1.0),
                 ("model", 1.0))


def _stress_fabric_lines(snaps: list) -> list[str]:
    """τ/p in the shear plane of each slab, measured and carried by its fabric, normal and tangential
    forces (:func:`multiscale.homogenize.stress_fabric`), at the snapshots where both slabs have it."""
    rows = [s for s in snaps if all((s[r]["fabric"] or {}).get("stress_fabric") for r in ("band", "host"))
            and not _isotropic(s["band"]["fabric"])]
    if not rows:
        return []
    lines = ["Where the shear stress comes from: τ/p = −s′xz/p of each slab's contacts (Love–Weber, compression "
             "positive), and the first-order shares of the anisotropies of the contact normals (a^c), of the mean "
             "normal force (a^n) and of the mean tangential force (a^t), (2/5) a^c + (2/5) a^n + (3/5) a^t "
             "(Ouadfel and Rothenburg 2001); the model with all its products kept closes most of the first-order "
             "sum's gap (what remains is the branch lengths' spread and higher harmonics)."
             + (" band − host: the difference of each, ± its 95 % interval (the paired jackknife over the fabric's "
                "tiles, the same tile left out of both slabs, t with g − 1 degrees of freedom)." if any(
                 (s.get("fabric_band_minus_host") or {}).get("stress_fabric") for s in rows) else ""), "",
             "| strain | slab | τ/p measured | normals | normal forces | tangential forces | first-order sum | "
             "model, all orders |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for s in rows:
        for region in ("band", "host"):
            sf = s[region]["fabric"]["stress_fabric"]
            lines.append(f"| {100 * s['strain']:g} % | {region} | "
                         + " | ".join(f"{-factor * sf[key][0][2]:.3f}" for key, factor in STRESS_SHARES) + " |")
        contrast = (s.get("fabric_band_minus_host") or {}).get("stress_fabric")
        if contrast:
            z = _z95(s["fabric_band_minus_host"])  # the fabric's tiles: the same jackknife groups
            lines.append(f"| {100 * s['strain']:g} % | band − host | "
                         + " | ".join(_share_contrast(contrast, key, factor, z) for key, factor in STRESS_SHARES) + " |")
    return lines + [""]


def _share_contrast(contrast: dict, key: str, factor: float, z: float) -> str:
    """band − host of one share of τ/p (``factor`` times −xz of tensor ``key``) ± its 95 % interval."""
    value = round(-factor * contrast["difference"][key][0][2], 3) + 0.0  # no "-0.000"
    se = contrast["se"]
    return f"{value:+.3f}" + ("" if se is None else f" ± {z * factor * se[key][0][2]:.3f}")


def _averages_lines(last: dict, regions: list[str]) -> list[str]:
    lines = ["## Averages at the last snapshot (diagonal xx, yy, zz, darcy)", "",
             "| region | FEM | arithmetic | harmonic | geometric | Kozeny–Carman |", "| --- | --- | --- | --- | --- | --- |"]
    for r in regions:
        x = last[r]
        if x["k_arithmetic_darcy"] is None:
            continue
        limits = x.get("k_floor_limited")
        diag = lambda mean: ", ".join(_k(x[f"k_{mean}_darcy"][i][i], _limits(limits, mean)[i])  # noqa: E731
                                      for i in range(3))
        fem = _limits(limits, "fem")
        if x.get("k_fem_darcy") is not None:
            fem_diag = diag("fem")
        else:  # results.json before the FEM's whole tensor was kept: xx and zz only
            fem_diag = f"{_k(x['k_parallel_darcy'], fem[0])}, –, {_k(x['k_normal_darcy'], fem[2])}"
        lines.append(f"| {r} | {fem_diag} | "
                     f"{diag('arithmetic')} | {diag('harmonic')} | {diag('geometric')} | "
                     f"{_f(x['k_kozeny_carman_darcy'], '.4g')} |")
    lines += ["", "The means are of the cells' whole tensors, and the FEM's diagonal is bounded by the harmonic and "
              "the arithmetic column only where the tensors are diagonal: with off-diagonal terms the no-flow "
              "permeameter gives k_jj between 1 / (K⁻¹)_jj and K_jj even for one uniform tensor (Renard & de Marsily "
              "1997), so the FEM can fall a little below the harmonic column's K_jj."]
    return _with_floor_note(lines)


def markdown_report(results: dict, figures: list[str], dem_summary: dict | None) -> str:
    """The report as markdown (figures referenced as ``figures/<name>``).

    Parameters
    ----------
    results : dict
        The ``results.json`` document (:func:`multiscale.report.build_results`).
    figures : list of str
        File names in the report's ``figures/`` folder, shown in this order.
    dem_summary : dict or None
        The DEM stage's ``summary.json`` (time step, overlaps, ranks), when the DEM ran.

    Returns
    -------
    str
        Markdown text: header, the paper beside ours, checks, snapshots, averages, DEM, timings, figures.
    """
    last = results["snapshots"][-1]
    lines = _header_lines(results)
    if last.get("band") and last.get("host"):
        lines += _beside_paper_lines(results)
    regions = [r for r in ("band", "host", "image") if last.get(r)]
    lines += _snapshot_lines(results, regions) + _fabric_lines(results) + _averages_lines(last, regions)
    dem_lines = _dem_lines(results.get("dem"))
    if dem_lines and dem_summary and "timestep" in dem_summary:
        d = dem_summary
        dem_lines[-1:-1] = [f"- mean overlap {d['mean_overlap_d50']:.2%} of d50; Love–Weber vs platen stress "
                            f"{d['love_weber_vs_platen_max_rel_err']:.2%}; time step {d['timestep']:.3g} s "
                            f"({d['timestep'] / d['critical_timestep']:.2f} of critical); inertial number "
                            f"{d['inertial_number']:.2g}; {d['ranks']} LIGGGHTS rank(s)",
                            # the servo lags dilation by about height x shear rate
                            f"- the platen stress within {d['normal_stress_max_rel_dev']:.1%} of the normal "
                            "stress while shearing (largest stray)"]
    lines += dem_lines
    lines += ["## Timings [s]", "", "| stage | seconds |", "| --- | --- |"]
    timings = results["timings"]
    ordered = sorted(timings, key=lambda k: STAGE_NAMES.index(k) if k in STAGE_NAMES else len(STAGE_NAMES))
    lines += [f"| {k} | {_f(timings[k], '.1f')} |" for k in ordered]
    if len(timings) > 1:  # the report's own time is not known while it is written
        lines.append(f"| total of these | {_f(sum(v for v in timings.values() if v is not None), '.1f')} |")
    lines += ["", "## Figures", ""]
    for name in figures:
        caption = next((c for pattern, c in CAPTIONS.items() if fnmatch.fnmatch(name, pattern)), None)
        lines += [f"![{name}](figures/{name})", ""] + ([f"`{name}`: {caption}", ""] if caption else [])
    lines += ["", f"Versions: {', '.join(f'{k} {v}' for k, v in results['versions'].items() if v)}"]
    stages = results.get("stage_versions") or {}
    if any(v is not None for v in stages.values()):
        ordered = sorted(stages, key=lambda k: STAGE_NAMES.index(k) if k in STAGE_NAMES else len(STAGE_NAMES))
        lines[-1] += "; stages: " + ", ".join(f"{k} {stages[k] or 'not recorded'}" for k in ordered)
    lines.append("")
    return "\n".join(lines)


def _inline(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


def html_report(markdown: str, images: dict[str, str]) -> str:
    r"""A self-contained HTML page of the markdown (figures embedded as base64 PNG).

    Only the markdown :func:`markdown_report` writes is understood: ``#`` headings, ``- `` items,
    ``|`` tables, ``**bold**``, back-quoted code and ``![name](figures/<file>)`` images.

    Parameters
    ----------
    markdown : str
        The report's markdown.
    images : dict of str to str
        Figure file name -> its PNG as base64 text; an image line naming another file stays a
        paragraph of text.

    Returns
    -------
    str
        The HTML document (UTF-8, inline style sheet), text HTML-escaped.

    Examples
    --------
    >>> page = html_report("# Results\n- **k** = `5` D\n| a | b |\n|---|---|\n| 1 | 2 |", {})
    >>> print("\n".join(page.splitlines()[2:-1]))
    <h1>Results</h1>
    <li><b>k</b> = <code>5</code> D</li>
    <table>
    <tr><th>a</th><th>b</th></tr>
    <tr><td>1</td><td>2</td></tr>
    </table>
    """
    body, table = [], []

    def flush_table() -> None:
        if table:
            rows = [r for r in table if not re.fullmatch(r"\|( *-+ *\|)+", r.replace(" ", "").replace("---", "-"))]
            rows = [r for r in rows if set(r.replace("|", "").strip()) - set("- ")]
            cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
            out = ["<table>"] + [f"<tr>{''.join(f'<{t}>{_inline(c)}</{t}>' for c in row)}</tr>"
                                 for row, t in zip(cells, ["th"] + ["td"] * (len(cells) - 1))] + ["</table>"]
            body.extend(out)
            table.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush_table()
        image = re.fullmatch(r"!\[(.*?)\]\(figures/(.+?)\)", line)
        if image and image.group(2) in images:
            body.append(f'<figure><img alt="{html.escape(image.group(1))}" '
                        f'src="data:image/png;base64,{images[image.group(2)]}"><figcaption>'
                        f"{html.escape(image.group(2))}</figcaption></figure>")
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("- "):
            body.append(f"<li>{_inline(line[2:])}</li>")
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    flush_table()
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
             "font-size:90%}img{max-width:100%}figure{margin:1em 0}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>multiscale report</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")

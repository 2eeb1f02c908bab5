"""scripts/reproduce_paper.py: the record's table of the paper's claims, judged on the committed record."""

import json
import sys

import pytest

from multiscale import DARCY
from multiscale.report import PAPER

from conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
import reproduce_paper  # noqa: E402


def test_the_claims_of_the_committed_record_are_judged_as_the_report_judges_them():
    results = json.loads((ROOT / "reproductions" / "paper" / "results.json").read_text())
    rows = {q: (p, o, ok) for q, p, o, ok in reproduce_paper._claims(results, PAPER, DARCY)}
    verdicts = {q.split(" (")[0] + (" exact" if "exact χ" in q else ""): ok for q, (_, _, ok) in rows.items()}
    # the paper's host chi falls; ours rises beyond the cells' 95 % interval, on voxels and exactly
    assert verdicts["χ host 0 → 12 %"] is False and verdicts["χ host 0 → 12 % exact"] is False
    assert verdicts["χ band 0 → 12 %"] is True and verdicts["χ band 0 → 12 % exact"] is True
    normal = next(v for q, v in rows.items() if q.startswith("k normal / d50², band / host (12 %"))
    # the paper's darcy values at d50 = 1 mm (the reading used everywhere): 900 D is 8.88e-4 d50^2
    assert normal[0].startswith(f"{900 * DARCY / 1e-6:.3g} / {480 * DARCY / 1e-6:.3g}") and normal[2] is True
    matched = next(v for q, v in rows.items() if "Kozeny–Carman" in q and q.startswith("k normal"))
    band, host = (results["snapshots"][-1][r] for r in ("band", "host"))
    shape = lambda n: n**3 / (1 - n) ** 2  # noqa: E731
    expected = band["k_normal_darcy"] * DARCY / results["d50"] ** 2 * shape(0.38) / shape(band["porosity"])
    assert matched[2] is None and float(matched[1].split(" / ")[0]) == pytest.approx(expected, rel=1e-2)


def test_the_report_moves_our_k_to_the_paper_porosity_as_the_record_does():
    from multiscale.report.text import markdown_report

    results = json.loads((ROOT / "reproductions" / "paper" / "results.json").read_text())
    rows = {q: o for q, _, o, _ in reproduce_paper._claims(results, PAPER, DARCY)}
    matched = next(o for q, o in rows.items() if "Kozeny–Carman" in q and q.startswith("k normal"))
    line = next(l for l in markdown_report(results, [], None).splitlines()  # noqa: E741
                if l.startswith("| k normal to the band / d50², last, ours at the paper's porosity"))
    band, host = matched.split(" / ")
    assert line.rstrip(" |").split(" | ")[2:5:2] == [band, host]


def test_the_record_judges_the_paper_s_fabric_statements():
    results = json.loads((ROOT / "reproductions" / "paper" / "results.json").read_text())
    claims = reproduce_paper._claims(results, PAPER, DARCY)
    rows = {q.split(" (")[0].split(":")[0]: (p, o, ok) for q, p, o, ok in claims}
    assert rows["isotropic contact fabric at the start of shear"][2] is True
    assert rows["the band's contact fabric not isotropic at the last snapshot"][2] is True
    # the band is the less anisotropic at 12 %, beyond the paired interval: the paper's reading fails
    paper, ours, ok = rows["the band's contact fabric more anisotropic than the host's at the last snapshot"]
    assert ok is False and paper.startswith('"considerable anisotropy') and "paired jackknife" in ours
    contrast = results["snapshots"][-1]["fabric_band_minus_host"]
    assert contrast["difference"] < -1.96 * contrast["se"] < 0


def test_a_record_of_one_snapshot_gets_its_table_with_the_change_claims_failed():
    """One snapshot has no change to judge: the dilation row reads False (as before the report's
    verdicts were shared) and no χ trend row appears, instead of a KeyError."""
    results = json.loads((ROOT / "reproductions" / "paper" / "results.json").read_text())
    results["snapshots"] = results["snapshots"][-1:]
    rows = {q: ok for q, _, _, ok in reproduce_paper._claims(results, PAPER, DARCY)}
    assert rows["porosity, band 0 → 12 % (dilates more than the host)"] is False
    assert not any(q.startswith("χ ") for q in rows)
    assert rows["porosity of the compacted assembly"] is True

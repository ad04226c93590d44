"""`taichi-sheets validate`: the report's structure, its order fit, and bad input."""
import json

import pytest

from taichi_sheets.cli import main
from taichi_sheets.validate import CASES, observed_order, select


def test_observed_order_reads_a_known_slope():
    rows = [dict(res=n, error=3.0 * n ** -2.0) for n in (8, 16, 32)]
    assert observed_order(rows) == pytest.approx(2.0)
    assert observed_order([dict(res=8, error=1e-8), dict(res=16, error=2e-8)]) != observed_order(rows)  # round-off


def test_every_case_declares_three_resolutions_and_quick_fits_a_subset():
    for c in CASES:
        assert len(c.full) >= 3 and (not c.quick or len(c.quick) >= 3), c.name
    assert {c.name for c in select(None, True)} < {c.name for c in select(None, False)}


def test_validate_writes_the_report_json_and_plots(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["validate", "--quick", "--cases", "poisson,free_fall", "--out", str(out)]) == 0
    doc = json.loads((out / "validation.json").read_text())
    assert [c["case"] for c in doc["cases"]] == ["poisson", "free_fall"]
    poisson = doc["cases"][0]
    assert [r["res"] for r in poisson["rows"]] == [16, 32, 64]
    assert all(r["wall_s"] >= 0 and r["error"] >= 0 for r in poisson["rows"])
    assert 1.8 < poisson["order"] < 2.3                      # the pressure solve is second order
    report = (out / "report.md").read_text()
    assert "| poisson |" in report and "round-off" in report  # free fall is exact to single precision
    assert (out / "all.png").exists() and (out / "poisson.png").exists()


def test_validate_names_bad_input(tmp_path, capsys):
    assert main(["validate", "--cases", "nope"]) == 2
    assert "unknown case(s) nope" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["validate", "--quick", "--cases", "poisson", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err


def test_the_dam_break_runs_beside_splishsplash_or_says_why_not():
    """Issue 13: the peer (SPlisHSPlasH DFSPH, the `peers` extra) runs the same nondimensional dam break in a
    subprocess; where it cannot (not installed, or its import segfaults) the report says why in one line."""
    from taichi_sheets import peers, validate
    case = next(c for c in CASES if c.name == "dam_break_2d")
    name, unavailable, measure, unit, full, quick = case.peer
    fake = validate.Case(case.name, case.what, case.reference, case.unit, case.full, case.quick, case.measure,
                         peer=(name, lambda: "pysplishsplash is not installed", measure, unit, full, quick))
    skipped = validate.run_peer(fake, quick=True)
    assert skipped["skipped"] == "pysplishsplash is not installed" and skipped["rows"] == []
    report = validate._report([dict(case=case.name, what=case.what, reference=case.reference, unit=case.unit,
                                    physics="core", rows=[dict(res=8, error=0.04, wall_s=1.0)], order=float("nan"),
                                    peers=[skipped])], {}, True, 1.0)
    assert f"{name} not run (pysplishsplash is not installed)" in report
    why = peers.splishsplash_unavailable()
    if why:
        pytest.skip(f"SPlisHSPlasH cannot run here: {why}")
    r = peers.dam_break_splishsplash(20)
    assert r["particles"] == 741 and len(r["Z"]) == 3
    assert all(abs(t - T) < 0.02 for t, T in zip(r["T"], (1.0, 2.0, 3.0)))  # its first steps past T = 1, 2, 3
    from taichi_sheets.validation import front_errors
    err = max(abs(v) for v in front_errors(r)["err_ref"])
    assert 0.1 < err < 0.35, err  # measured 0.22 at 20 particles per a (its front lags early), 0.04 at 50


@pytest.mark.slow
def test_the_3d_dam_break_runs_beside_splishsplash():
    """The peer's 3D slab (0.5a deep between walls 3 radii off the liquid, as the 2D case's): 20 particles
    per a fill 20 × 40 × 10 minus the gaps' rounding; its front lags as the 2D one does at that resolution
    (measured −17 % at T = 1 and 2, −14 % at 3; 40 per a: see benchmarks/README.md)."""
    from taichi_sheets import peers
    why = peers.splishsplash_unavailable()
    if why:
        pytest.skip(f"SPlisHSPlasH cannot run here: {why}")
    r = peers.dam_break_splishsplash(20, dim=3)
    assert 6000 <= r["particles"] <= 8000 and len(r["Z"]) == 3
    from taichi_sheets.validation import front_errors
    err = front_errors(r)["err_ref"]
    assert all(-0.3 < v < 0.0 for v in err), err

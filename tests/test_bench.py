"""The benchmarks run and report what they claim (tiny sizes: speed is measured by `taichi-sheets bench`,
never in tests)."""
import json

import pytest

from taichi_sheets import bench


def test_breakdown_reports_every_substep_and_the_sheet_share(tmp_path):
    res = bench.breakdown(tmp_path, 16, "cpu", substeps=3, scene_name="crown")
    saved = json.loads((tmp_path / "breakdown_3d_crown_16_cpu.json").read_text())
    assert saved["substeps"] == 3 and len(saved["substep_all_s"]) == 3
    stages = saved["stages_s"]
    assert stages["anisotropy"] > 0 and stages["pressure"] > 0
    # the stages are inside the substep: their sum cannot exceed it
    assert sum(stages.values()) <= 1.05 * saved["substep_s"]
    assert 0.0 < saved["sheet_stages_share"] < 1.0 and 0.0 < saved["sheet_stages_share_median"] < 1.0
    assert res["sheet_stages_share"] == saved["sheet_stages_share"]


def test_the_honey_breakdown_splits_the_coupled_solves_cost_into_its_parts(tmp_path):
    """Issue 11's yardstick, the coupled solve over the projection alone, as the product it is: unknowns
    × iterations × cost per unknown and iteration (each part from its own solve)."""
    res = bench.breakdown(tmp_path, 24, "cpu", substeps=2, scene_name="honey", settle=0.25)
    f = res["viscous_over_pressure_parts"]
    assert f["coupled_unknowns"] > 3 * f["projection_unknowns"]  # a velocity per face and axis, and the pressures
    assert f["coupled_iters"] > 0 and f["projection_iters"] > 0
    parts = (f["coupled_unknowns"] / f["projection_unknowns"]) * (f["coupled_iters"] / f["projection_iters"]) * \
        (f["coupled_us_per_unknown_iter"] / f["projection_us_per_unknown_iter"])
    assert parts == pytest.approx(res["viscous_over_pressure"], rel=1e-6)


def test_the_stokes_benchmark_runs_both_solvers_on_the_same_states(tmp_path):
    res = bench.stokes(tmp_path, 24, "cpu", settle=0.25, substeps=2)
    saved = json.loads((tmp_path / "stokes_honey_24_cpu.json").read_text())
    assert len(saved["substeps"]) == 2 and saved["speedup"] == res["speedup"]
    for r in saved["substeps"]:
        assert r["cg_iters"] > 0 and r["minres_iters"] > 0 and r["faces"] > 0
        assert r["max_diff"] < 0.05       # the two solve one problem (measured ≤ 1e-3 here)


@pytest.mark.slow
def test_compare_runs_another_revision_beside_this_tree(tmp_path):
    """`bench compare`: the revision is exported under another name and both step the same state,
    interleaved (here HEAD against the tree: the same code unless the tree has changes)."""
    from taichi_sheets.abtest import compare
    res = compare(tmp_path, "HEAD", 16, substeps=2, scene_name="crown")
    saved = json.loads((tmp_path / "compare_HEAD_crown_16.json").read_text())
    assert set(saved["versions"]) == {"this", "HEAD"}
    for v in saved["versions"].values():
        assert len(v["substep_s"]) == 2 and 0.0 < v["share"] < 1.0
    assert 0.0 < res["ratio_substep"] < 10.0 and 0.0 < res["ratio_sheet"] < 10.0
    import sys
    assert not any(m.startswith("taichi_sheets_ref") for m in sys.modules)  # nothing left behind


def test_compare_names_a_bad_revision_or_substep_count(tmp_path):
    from taichi_sheets.abtest import compare
    from taichi_sheets.errors import ConfigError
    with pytest.raises(ConfigError, match="--rev 'no-such-rev'"):
        compare(tmp_path, "no-such-rev", 16, substeps=2)
    with pytest.raises(ConfigError, match=r"--substeps 1 .*\[2, 1000\]"):
        compare(tmp_path, "HEAD", 16, substeps=1)

"""The benchmarks run and report what they claim (tiny sizes: speed is measured by `taichi-sheets bench`,
never in tests)."""
import json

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

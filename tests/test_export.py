"""USD export (`taichi-sheets export DIR --format usd`): the stage reads back as the run wrote it."""
import numpy as np
import pytest

from taichi_sheets import io as cache
from taichi_sheets.cli import main
from taichi_sheets.export import usd_unavailable


@pytest.fixture(scope="module")
def drop_run(tmp_path_factory):
    from taichi_sheets.runner import RunSettings, run
    out = tmp_path_factory.mktemp("usd") / "drop"
    return run(RunSettings("drop", out=str(out), dim=3, res=16, frames=3, fps=48, render=False, progress=False))


@pytest.mark.skipif(usd_unavailable() is not None, reason="usd-core is not installed (the `usd` extra)")
def test_a_runs_usd_stage_reads_back_frame_by_frame(drop_run, tmp_path):
    import trimesh
    from pxr import Usd, UsdGeom
    path = tmp_path / "drop.usdc"
    assert main(["export", str(drop_run), "--format", "usd", "--out", str(path)]) == 0
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 48 and (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1, 3)
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Particles"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Surface"))
    assert pts.GetPointsAttr().GetTimeSamples() == [1.0, 2.0, 3.0]
    for k in (1, 3):
        rec = cache.read_ply(drop_run / "particles" / f"{k:04d}.ply")
        x = np.array(pts.GetPointsAttr().Get(k))
        v = np.array(pts.GetVelocitiesAttr().Get(k))
        assert np.array_equal(x, np.stack([rec["x"], rec["y"], rec["z"]], 1))
        assert np.array_equal(v, np.stack([rec["vx"], rec["vy"], rec["vz"]], 1))
        assert np.allclose(np.array(pts.GetWidthsAttr().Get(k)), 2 * rec["radius"])
        flags = np.array(UsdGeom.PrimvarsAPI(pts).GetPrimvar("flags").Get(k))
        assert np.array_equal(flags, rec["flags"])
        m = trimesh.load(drop_run / "mesh" / f"{k:04d}.ply", process=False)
        assert np.allclose(np.array(mesh.GetPointsAttr().Get(k)), m.vertices, atol=1e-7)
        assert np.array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get(k)).reshape(-1, 3), m.faces)
    # the particles move between frames: the samples are per frame, not one copy
    assert not np.array_equal(np.array(pts.GetPointsAttr().Get(1)), np.array(pts.GetPointsAttr().Get(3)))


def test_export_mistakes_exit_2_naming_the_value(drop_run, tmp_path, capsys):
    assert main(["export", str(drop_run), "--format", "abc"]) == 2
    assert "--format 'abc' is not valid: one of usd" in capsys.readouterr().err
    assert main(["export", str(tmp_path)]) == 2
    assert "holds no scene.json" in capsys.readouterr().err
    if usd_unavailable() is None:
        assert main(["export", str(drop_run), "--out", str(tmp_path / "x.txt")]) == 2
        assert "must end in .usd" in capsys.readouterr().err

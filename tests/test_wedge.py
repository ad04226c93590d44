"""Wedges (`taichi-sheets wedge SCENE --set KEY=V1,V2 --res R1,R2`): every variant its own run,
a summary and a contact sheet; finished variants skipped, a killed wedge resumes; Ray optional."""
import importlib.util
import json

import pytest

from taichi_sheets.cli import main
from taichi_sheets.runner import RunSettings
from taichi_sheets.wedge import variants, wedge

BASE = dict(scene="dam-break", dim=2, frames=2, width=64, height=36, spp=1)


def test_variants_are_every_combination_with_readable_folder_names():
    vs = variants(["cfl=1,2", "pressure.tol=1e-5,1e-6"], "16,24")
    assert len(vs) == 8
    assert vs[0].name == "res16__cfl=1__pressure.tol=1e-5" and vs[0].res == 16
    assert {(v.res, v.sets["cfl"], v.sets["pressure.tol"]) for v in vs} == \
        {(r, c, t) for r in (16, 24) for c in ("1", "2") for t in ("1e-5", "1e-6")}


def test_a_wedge_runs_each_variant_skips_finished_ones_and_resumes_a_killed_one(tmp_path):
    said = []
    out = tmp_path / "w"
    # a variant killed after its first frame: its folder holds frame 1 of 2
    from taichi_sheets.runner import run
    run(RunSettings(**{**BASE, "frames": 1}, res=16, sets={"cfl": "2"}, out=str(out / "res16__cfl=2"),
                    progress=False))
    wedge(RunSettings(**BASE), ["cfl=1,2"], "16", out, use_ray=False, say=said.append)
    table = json.loads((out / "wedge.json").read_text())["variants"]
    assert [r["variant"] for r in table] == ["res16__cfl=1", "res16__cfl=2"]
    assert all(r["frames"] == 2 and r["res"] == 16 for r in table)
    rec = json.loads((out / "res16__cfl=2" / "scene.json").read_text())["run"]
    assert rec["sets"] == {"cfl": "2"} and rec["frames"] == 2
    assert (out / "summary.md").read_text().count("| res16__cfl=") == 2
    assert (out / "contact.png").exists()
    said.clear()
    wedge(RunSettings(**BASE), ["cfl=1,2"], "16", out, use_ray=False, say=said.append)
    assert sum("is finished, skipped" in s for s in said) == 2


def test_a_failing_variant_is_named_and_the_finished_ones_stay(tmp_path):
    from taichi_sheets.errors import ConfigError
    with pytest.raises(ConfigError, match=r"variant res16__cfl=99: cfl = 99.0 is out of range"):
        wedge(RunSettings(**BASE), ["cfl=1,99"], "16", tmp_path / "w", use_ray=False, say=lambda s: None)
    assert (tmp_path / "w" / "res16__cfl=1" / "particles" / "0002.ply").exists()


@pytest.mark.parametrize("args,words", [
    (["--set", "cfl=1,,2"], "give comma-separated values"),
    (["--res", "16,x"], "--res '16,x' is not valid"),
    (["--set", "cfl=1,2", "--set", "cfl=3"], "is given twice"),
    (["--set", "cfl=" + ",".join(str(k) for k in range(1, 20)), "--set", "pressure.tol=" + ",".join(["1e-6"] * 20)],
     "valid range [1, 256]"),
    (["--frames", "0"], "--frames"),
])
def test_wedge_mistakes_exit_2_naming_the_value(args, words, tmp_path, capsys):
    assert main(["wedge", "dam-break", "--out", str(tmp_path / "w")] + args) == 2
    assert words in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (the `ray` extra)")
def test_a_two_variant_wedge_runs_as_tasks_on_a_local_ray_runtime(tmp_path):
    import ray
    said = []
    try:
        wedge(RunSettings(**BASE), ["cfl=1,2"], None, tmp_path / "w", workers=2, say=said.append)
        assert any("as Ray tasks (local runtime)" in s for s in said)
        table = json.loads((tmp_path / "w" / "wedge.json").read_text())["variants"]
        assert sorted(r["variant"] for r in table) == ["cfl=1", "cfl=2"] and all(r["frames"] == 2 for r in table)
    finally:
        ray.shutdown()


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (the `ray` extra)")
def test_render_with_workers_makes_the_same_images_as_one_process(tmp_path):
    import imageio.v3 as iio
    import numpy as np
    import ray
    from taichi_sheets.runner import run
    out = run(RunSettings("drop", dim=3, res=12, frames=3, fps=48, render=False, mesh=False, out=str(tmp_path / "d"),
                          progress=False))
    pic = ["--width", "48", "--height", "27", "--spp", "1"]
    try:
        assert main(["render", str(out), "--workers", "2"] + pic) == 0
        par = [iio.imread(out / "render" / f"{k:04d}.png") for k in (1, 2, 3)]
    finally:
        ray.shutdown()
    assert main(["render", str(out), "--force"] + pic) == 0
    one = [iio.imread(out / "render" / f"{k:04d}.png") for k in (1, 2, 3)]
    assert all(np.array_equal(a, b) for a, b in zip(par, one))

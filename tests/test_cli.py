"""The command line and output contracts of SPEC §7."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from taichi_sheets import cli
from taichi_sheets import io as cache

RUN = [sys.executable, "-m", "taichi_sheets.cli"]


def _cli(args, capsys):
    rc = cli.main(args)
    return rc, capsys.readouterr().err.strip()


def test_list_names_every_builtin(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("hydrostatic", "dam-break", "drop"):
        assert name in out


@pytest.mark.parametrize("args,words", [
    (["run", "nosuch"], ["nosuch", "dam-break"]),
    (["run", "dam-break", "--set", "bogus=1"], ["bogus", "cfl"]),
    (["run", "dam-break", "--res", "0"], ["--res", "[8, 2048]"]),
    (["run", "dam-break", "--set", "cfl=-1"], ["cfl", "(0.0, 10.0]"]),
    (["run", "dam-break", "--set", "material.density=0"], ["material.density", "(0.0"]),
    (["run", "dam-break", "--set", "scene.a=-2"], ["scene 'dam-break'"]),
    (["run", "dam-break", "--set", "scene.nope=1"], ["scene.nope", "scene.a"]),
    (["run", "dam-break", "--fps", "nan"], ["--fps"]),
])
def test_bad_input_exits_2_with_one_line(args, words, capsys, tmp_path):
    rc, err = _cli(args + ["--out", str(tmp_path / "o")], capsys)
    assert rc == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def _scene_file(tmp_path, body):
    f = tmp_path / "scene.py"
    f.write_text("from taichi_sheets.scene import *\nfrom taichi_sheets.shapes import *\n" + body)
    return str(f)


def test_liquid_outside_domain_and_bad_meshes_exit_2(tmp_path, capsys):
    f = _scene_file(tmp_path, "def build():\n    return Scene('s', 2, (1.0, 1.0), "
                              "liquids=[LiquidBody(Sphere((3.0, 3.0), 0.2))])\n")
    rc, err = _cli(["run", f, "--out", str(tmp_path / "a")], capsys)
    assert rc == 2 and "outside the domain" in err
    (tmp_path / "junk.obj").write_text("this is not a mesh\n")
    for mesh in ("missing.obj", str(tmp_path / "junk.obj")):
        f = _scene_file(tmp_path, f"def build():\n    return Scene('s', 3, (1, 1, 1), "
                                  f"liquids=[LiquidBody(Mesh({mesh!r}))])\n")
        rc, err = _cli(["run", f, "--out", str(tmp_path / "b")], capsys)
        assert rc == 2 and "mesh" in err and len(err.splitlines()) == 1, err


def test_mesh_shape_seeds_its_volume(tmp_path):
    from taichi_sheets.scene import LiquidBody, Scene
    from taichi_sheets.shapes import Mesh
    from taichi_sheets.solver import Simulation
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    m = Mesh(os.path.join(root, "assets", "meshes", "sphere.obj"), offset=(0.5, 0.5, 0.5))
    sim = Simulation(Scene("m", 3, (1, 1, 1), liquids=[LiquidBody(m)]), res=32)
    vol = sim.p.n * sim.d0 ** 3
    assert abs(vol - m._mesh.volume) / m._mesh.volume < 0.05


def test_nan_mid_run_exits_1_and_keeps_frames(tmp_path, capsys, monkeypatch):
    from taichi_sheets.solver import Simulation
    orig = Simulation.step

    def step(self, dt):
        if self.frame == 2:  # poison the state after two good frames
            d = self.p.numpy()
            d["v"][:5] = np.nan
            self.p.load(d)
        return orig(self, dt)
    monkeypatch.setattr(Simulation, "step", step)
    out = tmp_path / "nan"
    rc, err = _cli(["run", "dam-break", "--res", "32", "--frames", "4", "--out", str(out), "--no-render",
                    "--quiet"], capsys)
    assert rc == 1 and "NaN" in err and "Hint" in err
    assert sorted(p.name for p in (out / "particles").iterdir()) == ["0001.ply", "0002.ply"]


def test_outputs_follow_the_contract(tmp_path, capsys):
    import trimesh
    out = tmp_path / "db"
    rc, _ = _cli(["run", "dam-break", "--res", "32", "--frames", "3", "--out", str(out), "--seed", "4",
                  "--quiet"], capsys)
    assert rc == 0
    meta = json.loads((out / "scene.json").read_text())
    assert meta["seed"] == 4 and meta["backend"] == "cpu" and meta["solver"]["cfl"] == 1.0
    visc = meta["physics"]["viscosity"]  # water at 15 cm: the criterion says no, and why
    assert visc["enabled"] is False and visc["fourier_number"] < 0.1 and "ν·T/Δx²" in visc["why"]
    rows = cache.read_stats(out / "stats.jsonl")
    assert [r["frame"] for r in rows] == [1, 2, 3]
    for key in ("frame", "time", "wall_s", "substeps", "n_particles", "mass", "volume", "max_speed", "max_cfl"):
        assert key in rows[0]
    assert rows[0]["mass"] == rows[-1]["mass"]
    pc = trimesh.load(out / "particles" / "0003.ply")
    rec = cache.read_ply(out / "particles" / "0003.ply")
    assert len(pc.vertices) == rows[-1]["n_particles"] == len(rec)
    assert np.allclose(pc.vertices[:, 0], rec["x"]) and np.all(rec["z"] == 0)
    assert np.isclose(rec["mass"].sum(), rows[-1]["mass"], rtol=1e-5)
    assert (out / "render" / "0003.png").exists()


def test_resume_after_kill_continues_from_last_frame(tmp_path):
    args = ["run", "dam-break", "--res", "32", "--frames", "8", "--no-render", "--quiet", "--seed", "2"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    full = tmp_path / "full"
    subprocess.run(RUN + args + ["--out", str(full)], check=True, env=env, capture_output=True, timeout=300)
    cut = tmp_path / "cut"
    proc = subprocess.Popen(RUN + args + ["--out", str(cut)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while not (cut / "particles" / "0003.ply").exists() and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(list((cut / "particles").glob("*.ply")))
    assert 3 <= done < 8
    r = subprocess.run(RUN + ["run", "dam-break", "--resume", "--out", str(cut), "--quiet"], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = cache.read_stats(cut / "stats.jsonl")
    assert [row["frame"] for row in rows] == list(range(1, 9))
    a, b = cache.read_ply(full / "particles" / "0008.ply"), cache.read_ply(cut / "particles" / "0008.ply")
    assert np.array_equal(a, b)  # the resumed run is the uninterrupted one, bit for bit


def test_3d_run_writes_meshes_and_images_and_render_makes_turntable_and_video(tmp_path, capsys):
    out = tmp_path / "drop"
    rc = cli.main(["run", "drop", "--res", "16", "--frames", "2", "--out", str(out), "--quiet",
                   "--width", "48", "--height", "32", "--spp", "1"])
    assert rc == 0
    import trimesh
    mesh = trimesh.load(out / "mesh" / "0002.ply")
    assert mesh.is_watertight and len(mesh.faces) > 100
    assert (out / "render" / "0002.png").exists()
    stats = [json.loads(line) for line in (out / "stats.jsonl").read_text().splitlines()]
    assert {"n_thin", "n_inserted", "n_removed", "mass"} <= set(stats[-1])
    rc = cli.main(["render", str(out), "--turntable", "3", "--width", "32", "--height", "24", "--spp", "1",
                   "--video"])
    assert rc == 0
    assert sorted(p.name for p in (out / "turntable").glob("*.png")) == ["0001.png", "0002.png", "0003.png"]
    assert (out / "turntable.mp4").stat().st_size > 0
    # a cache of meshes only renders too, and looks like the render from its particles
    import imageio.v3 as iio
    import shutil
    assert cli.main(["render", str(out), "--force", "--width", "48", "--height", "32", "--spp", "1"]) == 0
    from_particles = iio.imread(out / "render" / "0002.png").astype(float)
    shutil.rmtree(out / "particles")
    assert cli.main(["render", str(out), "--force", "--width", "48", "--height", "32", "--spp", "1"]) == 0
    from_meshes = iio.imread(out / "render" / "0002.png").astype(float)
    # in 4×4-pixel blocks (the pool fills this picture, and the voxelised mesh shades its crater differently at
    # pixel scale): 4 % of blocks differ by more than 24; the same picture shifted by 6 pixels: 16 %, empty: 28 %
    def blocks(im):
        return im.reshape(8, 4, 12, 4, 3).mean((1, 3))
    assert np.mean(np.abs(blocks(from_meshes) - blocks(from_particles)).max(-1) > 24) < 0.1
    rc = cli.main(["render", str(out), "--preview", "--force", "--width", "32", "--height", "24"])
    assert rc == 0
    rc, err = _cli(["render", str(out), "--width", "3"], capsys)
    assert rc == 2 and "--width 3" in err and "[8, 8192]" in err
    rc, err = _cli(["render", str(tmp_path / "nothing")], capsys)
    assert rc == 2 and "no scene.json" in err


def _one_line_exit_2(args, capsys, *words):
    rc, err = _cli(args, capsys)
    assert rc == 2, (args, rc, err)
    lines = [ln for ln in err.splitlines() if not ln.startswith(("render: ", "taichi-sheets: running"))]  # progress
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return err


def test_a_new_users_mistakes_exit_2_with_one_line_that_names_them(tmp_path, capsys):
    """SPEC §13 hard cases found by trying the CLI as a new user would (issue 13)."""
    base = ["--res", "16", "--dim", "2", "--no-render", "--quiet"]
    run = tmp_path / "run"
    assert _cli(["run", "hydrostatic", *base, "--frames", "2", "--out", str(run)], capsys)[0] == 0
    # --out naming a file
    (tmp_path / "afile").write_text("x")
    _one_line_exit_2(["run", "hydrostatic", *base, "--out", str(tmp_path / "afile")], capsys, "afile", "not a folder")
    # a new run into a folder that holds a run: refused (frames would mix); --overwrite replaces it
    _one_line_exit_2(["run", "hydrostatic", *base, "--frames", "1", "--out", str(run)], capsys,
                     "already holds a run of 'hydrostatic' (2 of 2 frames)", "--resume", "--overwrite")
    # --resume with settings that differ from the recorded run: refused, naming each difference
    _one_line_exit_2(["run", "hydrostatic", "--resume", "--out", str(run), "--res", "24", "--seed", "3",
                            "--set", "cfl=0.5"], capsys, "--res 24 (recorded 16)", "--seed 3 (recorded 0)", "cfl")
    _one_line_exit_2(["run", "dam-break", "--resume", "--out", str(run)], capsys, "scene 'dam-break'")
    # damaged caches: a truncated PLY (render), a truncated checkpoint and a bad stats line (resume)
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in ("scene.json", "stats.jsonl", "checkpoint.npz"):
        (bad / f).write_bytes((run / f).read_bytes())
    (bad / "particles").mkdir()
    (bad / "particles" / "0001.ply").write_bytes((run / "particles" / "0001.ply").read_bytes()[:400])
    _one_line_exit_2(["render", str(bad), "--preview", "--width", "32", "--height", "18"], capsys,
                     "0001.ply", "truncated")
    (bad / "stats.jsonl").write_text((run / "stats.jsonl").read_text() + "{bad\n")
    _one_line_exit_2(["run", "hydrostatic", "--resume", "--out", str(bad), "--frames", "3", "--quiet"], capsys,
                     "stats.jsonl", "line 3")
    (bad / "checkpoint.npz").write_bytes((run / "checkpoint.npz").read_bytes()[:1000])
    _one_line_exit_2(["run", "hydrostatic", "--resume", "--out", str(bad), "--frames", "3", "--quiet"], capsys,
                     "checkpoint", "delete it")
    # a scene whose build() raises, and one with nothing in it
    f = _scene_file(tmp_path, "def build():\n    return 1 / 0\n")
    _one_line_exit_2(["run", f, "--out", str(tmp_path / "z")], capsys, "ZeroDivisionError", "scene.py:4")
    f = _scene_file(tmp_path, "def build():\n    return Scene('void', 2, (1.0, 1.0))\n")
    _one_line_exit_2(["run", f, "--out", str(tmp_path / "v")], capsys, "no liquid and no emitter")
    # a parser error names the right command
    with pytest.raises(SystemExit) as e:
        cli.main(["run", "hydrostatic", "-q"])
    assert e.value.code == 2 and "(see `taichi-sheets run --help`)" in capsys.readouterr().err
    # and the refused runs wrote nothing into the first run's folder
    assert sorted(p.name for p in (run / "particles").iterdir()) == ["0001.ply", "0002.ply"]
    assert cache.read_json(run / "scene.json")["run"]["res"] == 16
    assert _cli(["run", "hydrostatic", *base, "--frames", "1", "--out", str(run), "--overwrite"], capsys)[0] == 0
    assert sorted(p.name for p in (run / "particles").iterdir()) == ["0001.ply"]
    assert [r["frame"] for r in cache.read_stats(run / "stats.jsonl")] == [1]


def test_arch_cuda_without_cuda_is_refused_not_recorded_as_cuda():
    code = ("from taichi_sheets import backend\n"
            "print(backend._cuda_available())\n"
            "try:\n    print(backend.init('cuda', quiet=True))\n"
            "except Exception as e:\n    print(type(e).__name__, e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    has_cuda, last = [ln for ln in r.stdout.splitlines() if ln.strip() and not ln.startswith("[Taichi]")][-2:]
    if has_cuda == "True":  # pragma: no cover - a machine with CUDA
        assert last == "cuda"
    else:
        assert last.startswith("ConfigError") and "--arch cuda" in last, r.stdout

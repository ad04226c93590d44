"""The headless renderer: silhouettes where optics says, reproducible images, a stored baseline."""
import os
from pathlib import Path

import numpy as np
import pytest

from taichi_sheets.render import Camera, optics_for, render_field, render_frame

DATA = Path(__file__).parent / "data"


def sphere_field(R, c, h, n):
    origin = np.zeros(3)
    g = np.stack(np.meshgrid(*([np.arange(n) * h] * 3), indexing="ij"), -1)
    r = np.linalg.norm(g - c, axis=-1)
    return np.clip(0.5 - (r - R) / (4 * h), 0.0, 1.0).astype(np.float32), origin


R, D, FOV = 0.03, 0.25, 40.0


def _sphere_view(material):
    """A sphere of radius R seen from D away (64×64, one sample): its field, centre, and render args."""
    h, n = 0.002, 64
    c = np.full(3, 0.5 * h * (n - 1)) + np.array([0.0, 0.02, 0.0])
    f, origin = sphere_field(R, c, h, n)
    cam = Camera(c + np.array([0.0, 0.0, D]), c, FOV)
    size = (h * (n - 1),) * 3
    return f, c, (origin, h, 0.5, size, cam, optics_for(material), 64, 64, 1)


def test_analytic_sphere_silhouette_and_reproducibility():
    f, c, args = _sphere_view("blood")   # opaque: a clean silhouette
    origin, h, _, size, cam, _, _, _, _ = args
    fov = FOV
    img = render_field(f, *args).astype(int)
    empty = render_field(np.zeros_like(f), *args).astype(int)
    mask = np.abs(img - empty).max(-1) > 2
    expected = np.tan(np.arcsin(R / D)) / np.tan(np.radians(fov) / 2) * 32
    # silhouette radius along the centre rows and columns (the shadow on the ground lies elsewhere)
    across = 0.5 * mask[31:33, :].sum(1).mean()
    down = 0.5 * mask[:, 31:33].sum(0).mean()
    assert abs(across - expected) <= 1.0 and abs(down - expected) <= 1.0, (across, down, expected)
    xs = np.nonzero(mask[31])[0]
    assert abs(xs.mean() - 31.5) < 0.5
    again = render_field(f, origin, h, 0.5, size, cam, optics_for("water"), 64, 64, 4)
    assert np.array_equal(again, render_field(f, origin, h, 0.5, size, cam, optics_for("water"), 64, 64, 4))


def _dam_break_frame():
    from taichi_sheets.scenes import load_scene
    from taichi_sheets.solver import Simulation
    sim = Simulation(load_scene("dam-break", 3), res=16)
    for _ in range(3):
        sim.step(1 / 24)
    return sim.p.numpy()["x"].astype(float), sim.dx, sim.grid.size


def test_dam_break_render_matches_stored_baseline():
    import imageio.v3 as iio
    x, dx, size = _dam_break_frame()
    img, _, _ = render_frame(x, dx, size, "water", None, 0.0, 96, 64, 2)
    path = DATA / "dam_break_96x64.png"
    if os.environ.get("TAICHI_SHEETS_WRITE_BASELINE") == "1":  # a deliberate new baseline: look, then commit
        DATA.mkdir(exist_ok=True)
        iio.imwrite(path, img)
    if not path.exists():  # a missing baseline is a failure, not a skip: the test would check nothing
        pytest.fail(f"render baseline {path} is missing; write it with TAICHI_SHEETS_WRITE_BASELINE=1, "
                    "look at it and commit it")
    base = iio.imread(path).astype(float)

    def changed(im):  # fraction of pixels that differ visibly (by more than 6/255 in some channel)
        return float(np.mean(np.abs(im.astype(float) - base).max(-1) > 6))
    # particles jittered by 0.2 Δx change ~2 % of the pixels; 5 % is the tolerance
    assert changed(img) < 0.05
    # the tolerance still catches a missing or misplaced liquid (the liquid is ~9 % of this picture)
    shifted, _, _ = render_frame(x + np.array([0.3 * size[0], 0.0, 0.0]), dx, size, "water", None, 0.0, 96, 64, 2)
    gone, _, _ = render_frame(x[:1], dx, size, "water", None, 0.0, 96, 64, 2)
    assert changed(shifted) > 0.07 and changed(gone) > 0.07


def test_materials_differ_as_they_should():
    """Honey is amber and blood deep red where the liquid is thick; water stays clear."""
    h, n = 0.002, 48
    c = np.full(3, 0.5 * h * (n - 1))
    f, origin = sphere_field(0.03, c, h, n)
    cam = Camera(c + np.array([0.0, 0.0, 0.2]), c, 40.0)
    size = (h * (n - 1),) * 3
    centre = {m: render_field(f, origin, h, 0.5, size, cam, optics_for(m), 32, 32, 1)[14:18, 14:18].mean((0, 1))
              for m in ("water", "honey", "blood")}
    r, g, b = centre["honey"]
    assert r > g > b and r > 1.5 * b
    r, g, b = centre["blood"]
    assert r > 2 * g and r > 2 * b
    r, g, b = centre["water"]
    assert min(r, g, b) > 0.6 * max(r, g, b)


def test_a_scenes_wall_is_drawn_where_its_plane_crosses_the_view():
    """A planar collider (the blood-spurt wall) appears, inside the domain only: a camera looking along
    −z at a wall x = 0.08 of a 0.126 m domain sees it on the right of the image, not on the left."""
    h, n = 0.002, 64
    size = (h * (n - 1),) * 3
    f = np.zeros((n, n, n), np.float32)
    c = np.array([0.063, 0.04, 0.063])
    cam = Camera(c + np.array([0.0, 0.0, 0.25]), c, 40.0)
    args = (np.zeros(3), h, 0.5, size, cam, optics_for("blood"), 64, 64, 1)
    plain = render_field(f, *args).astype(int)
    wall = render_field(f, *args, wall=((0.08, 0.0, 0.063), (-1.0, 0.0, 0.0))).astype(int)
    diff = np.abs(wall - plain).max(-1) > 2
    cols = np.nonzero(diff.any(0))[0]
    assert len(cols) > 0 and cols.min() >= 32, cols    # right of the centre (x = 0.063 m) only
    assert not diff[:, :30].any()


def test_bubbles_show_as_air_inclusions_inside_the_liquid_only():
    """A bubble inside a honey sphere changes the pixels it covers (light through it skips its chord,
    its rim reflects); elsewhere the image is unchanged, and a bubble outside the liquid is not drawn."""
    f, c, args = _sphere_view("honey")
    fov = FOV
    plain = render_field(f, *args).astype(int)
    r = 0.008
    inc = render_field(f, *args, bubbles=(c[None] + np.array([[0.0, 0.0, 0.01]]), r)).astype(int)
    diff = np.abs(inc - plain).max(-1) > 2
    rad_px = np.tan(np.arcsin(r / (D - 0.01))) / np.tan(np.radians(fov) / 2) * 32
    ys, xs = np.nonzero(diff)
    assert diff.sum() >= 0.5 * np.pi * rad_px ** 2, (diff.sum(), rad_px)   # the bubble's disc shows
    assert np.abs(xs - 31.5).max() <= 1.5 * rad_px + 2 and np.abs(ys - 31.5).max() <= 1.5 * rad_px + 2
    away = c[None] + np.array([[0.0, 0.045, 0.0]])                         # above the sphere, in air
    assert np.array_equal(render_field(f, *args, bubbles=(away, r)), plain.astype(np.uint8))


def test_one_camera_keeps_every_frame_of_the_crown_in_the_picture(tmp_path):
    """The run's camera (recorded in scene.json) and `render DIR`'s (fitted to the liquid over all
    frames) see every vertex of every frame's surface mesh inside the picture, off its border."""
    import trimesh
    from taichi_sheets import io as cache
    from taichi_sheets.pictures import PictureSettings, for_cache
    from taichi_sheets.render.camera import Camera, View
    from taichi_sheets.runner import RunSettings, run
    out = run(RunSettings("crown", out=str(tmp_path / "c"), res=16, render=False, progress=False))
    meshes = sorted((out / "mesh").glob("*.ply"))
    assert len(meshes) == 16
    rec = cache.read_json(out / "scene.json")["pictures"]["camera"]
    cams = {"run": Camera(np.array(rec["position"]), np.array(rec["target"]), rec["fov_deg"])}
    for name in ("three-quarter", "front", "top"):
        pics, _ = for_cache(out, PictureSettings(160, 90), View(name))
        cams[name] = pics.camera()
    for name, cam in cams.items():
        worst = 0.0
        for f in meshes:
            u, v, z = cam.project(trimesh.load(f).vertices, 16 / 9)
            assert np.all(z > 0)
            worst = max(worst, np.abs(u).max(), np.abs(v).max())
        assert worst < 0.99, (name, worst)
        assert worst > 0.6, (name, worst)        # and the liquid fills the picture, not a speck in it
    # the old default (1.7 × the half-diagonal from the scene's target) let the crown grow out of the picture
    from taichi_sheets.render.camera import _direction
    size = np.array(cache.read_json(out / "scene.json")["grid"]["cells"]) * cache.read_json(out / "scene.json")["grid"]["dx_m"]
    t = np.array([0.5 * size[0], 0.3 * size[1], 0.5 * size[2]])
    old = Camera(t + 1.7 * 0.5 * np.linalg.norm(size) * _direction(0.0, 28.0), t)
    u, v, _ = old.project(trimesh.load(meshes[-1]).vertices, 16 / 9)
    assert max(np.abs(u).max(), np.abs(v).max()) > 1.0


def test_camera_options_name_themselves_when_wrong(tmp_path, capsys):
    from taichi_sheets.cli import main
    for args, words in ((["--camera", "fish"], "--camera 'fish' is not valid: one of three-quarter"),
                        (["--camera-pos", "0,0,1"], "--camera-pos and --camera-target go together"),
                        (["--camera-pos", "0,0,1", "--camera-target", "0,1"], "--camera-target '0,1' is not valid"),
                        (["--fov", "0"], "--fov 0.0 is out of range: valid range [5, 120] degrees"),
                        (["--tank", "jar"], "--tank 'jar' is not valid: one of auto, none, matte, glass")):
        assert main(["run", "drop", "--out", str(tmp_path / "o")] + args) == 2
        assert words in capsys.readouterr().err
    # an explicit camera is used as given
    from taichi_sheets.render.camera import View
    cam = View(position="0.1,0.2,0.3", target="0,0.05,0").camera(np.zeros(3), np.ones(3), {}, 16 / 9)
    assert np.allclose(cam.position, [0.1, 0.2, 0.3]) and np.allclose(cam.target, [0, 0.05, 0])


def test_the_tank_is_drawn_as_asked_and_the_liquid_shows_through_glass():
    from taichi_sheets.errors import ConfigError
    from taichi_sheets.render.camera import View
    h, n = 0.002, 64
    size = np.full(3, h * (n - 1))
    c = 0.5 * size * np.array([1.0, 0.5, 1.0])
    f, origin = sphere_field(0.25 * size[0], c, h, n)
    cam = View().camera(np.zeros(3), size, {}, 1.0)
    img = {t: render_field(f, origin, h, 0.5, size, cam, optics_for("blood"), 48, 48, 1, tank=t).astype(int)
           for t in ("none", "matte", "glass")}
    empty = {t: render_field(np.zeros_like(f), origin, h, 0.5, size, cam, optics_for("water"), 48, 48, 1,
                             tank=t).astype(int) for t in ("none", "matte", "glass")}
    u, v, _ = cam.project(np.array([[0.5 * size[0], 0.95 * size[1], 0.0]]), 1.0)   # the far wall, near its top
    px, py = int((u[0] + 1) * 24), int((1 - v[0]) * 24)
    # matte: the far wall hides the sky behind it; none: the sky shows there
    wall = (slice(py, py + 4), slice(px - 4, px + 4))
    assert np.abs(empty["matte"][wall] - empty["none"][wall]).mean() > 20
    # glass: every pixel through it changes a little (tint, reflection), the liquid still shows through
    changed = np.abs(empty["glass"] - empty["none"]).max(-1)
    assert 0.2 < np.mean(changed > 2) and np.abs(empty["glass"] - empty["none"]).mean() < 25
    drop = np.abs(img["glass"] - empty["glass"]).max(-1) > 12
    u, v, _ = cam.project(c[None], 1.0)
    assert drop[int((1 - v[0]) * 24), int((u[0] + 1) * 24)] and 0.01 < drop.mean() < 0.5
    with pytest.raises(ConfigError, match="--tank 'jar' is not valid: one of none, matte, glass"):
        render_field(f, origin, h, 0.5, size, cam, optics_for("water"), 16, 16, 1, tank="jar")


def test_a_scenes_plate_and_nozzle_are_drawn_where_they_are():
    from taichi_sheets.pictures import props_of
    from taichi_sheets.render.camera import View
    size = np.array([0.04, 0.04, 0.04])
    desc = {"solids": [{"shape": {"type": "Cylinder", "center": [0.02, 0.01, 0.02], "radius": 0.006,
                                  "half_height": 0.001, "axis": 1}}],
            "emitters": [{"center": [0.02, 0.03, 0.02], "velocity": [0.0, -1.0, 0.0], "radius": 0.002}],
            "camera": {"nozzle": True}}
    props = props_of(desc, size)
    assert np.allclose(props[0], [0.02, 0.01, 0.02, 0, 1, 0, 0.006, 0.001])
    assert np.allclose(props[1], [0.02, 0.035, 0.02, 0, 1, 0, 0.0026, 0.005])   # mouth to the domain's top
    assert len(props_of({**desc, "camera": {}}, size)) == 1                        # nozzles only when asked
    cam = View().camera(np.zeros(3), size, {}, 1.0)
    f = np.zeros((21, 21, 21), np.float32)
    args = (np.zeros(3), 0.002, 0.5, size, cam, optics_for("water"), 48, 48, 1)
    bare = render_field(f, *args).astype(int)
    drawn = render_field(f, *args, props=props).astype(int)
    for c in (props[0, :3] + [0, 0.001, 0], props[1, :3]):
        u, v, _ = cam.project(c[None], 1.0)
        px, py = int((u[0] + 1) * 24), int((1 - v[0]) * 24)
        assert np.abs(drawn[py, px] - bare[py, px]).max() > 20
    assert np.mean(np.abs(drawn - bare).max(-1) > 20) < 0.2                      # and only there

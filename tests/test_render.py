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
    img, _, _ = render_frame(x, dx, size, "water", None, 0.0, 48, 32, 2)
    path = DATA / "dam_break_48x32.png"
    if os.environ.get("TAICHI_SHEETS_WRITE_BASELINE") == "1":  # a deliberate new baseline: look, then commit
        DATA.mkdir(exist_ok=True)
        iio.imwrite(path, img)
    if not path.exists():  # a missing baseline is a failure, not a skip: the test would check nothing
        pytest.fail(f"render baseline {path} is missing; write it with TAICHI_SHEETS_WRITE_BASELINE=1, "
                    "look at it and commit it")
    base = iio.imread(path).astype(float)

    def changed(im):  # fraction of pixels that differ visibly (by more than 12/255 in some channel)
        return float(np.mean(np.abs(im.astype(float) - base).max(-1) > 12))
    # particles jittered by 0.2 Δx change ~2 % of the pixels; 5 % is the tolerance
    assert changed(img) < 0.05
    # the tolerance still catches a missing or misplaced liquid
    shifted, _, _ = render_frame(x + np.array([0.3 * size[0], 0.0, 0.0]), dx, size, "water", None, 0.0, 48, 32, 2)
    gone, _, _ = render_frame(x[:1], dx, size, "water", None, 0.0, 48, 32, 2)
    assert changed(shifted) > 0.1 and changed(gone) > 0.1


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

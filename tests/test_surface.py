"""Surface meshes from particles (SPEC §5): closed, the right volume, no holes in thin sheets."""
import numpy as np
import pytest

from taichi_sheets.surface import SurfaceParams, reconstruct

DX = 0.01
D0 = 0.5 * DX
L = 0.3


def lattice_points():
    ax = (np.arange(int(L / D0)) + 0.5) * D0
    return np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)


@pytest.mark.parametrize("shape", ["sphere", "box", "pool"])
def test_mesh_of_sampled_liquid_is_closed_with_its_volume(shape):
    g, c = lattice_points(), np.full(3, 0.5 * L)
    sel = {"sphere": np.linalg.norm(g - c, axis=1) < 0.06,
           "box": np.all(np.abs(g - c) < 0.05, axis=1),
           "pool": (g[:, 1] < 0.05) & np.all(np.abs((g - c)[:, [0, 2]]) < 0.08, axis=1)}[shape]
    x = g[sel]
    _, _, mesh = reconstruct(x, DX, (L, L, L))
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0                                          # faces oriented outward
    assert abs(mesh.volume / (len(x) * D0 ** 3) - 1) < 0.03


def test_one_particle_thick_plane_meshes_without_holes():
    a, b = np.meshgrid(np.arange(-20, 21) * D0, np.arange(-20, 21) * D0, indexing="ij")
    x = np.stack([a.ravel(), np.zeros(a.size), b.ravel()], -1) + 0.5 * L
    _, _, mesh = reconstruct(x, DX, (L, L, L))
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1
    assert mesh.euler_number == 2                                   # a closed slab: no hole anywhere
    ext = mesh.bounds[1] - mesh.bounds[0]
    assert ext[0] > 40 * D0 and ext[2] > 40 * D0 and ext[1] < 3 * D0
    # isotropic kernels of the same size leave holes in it: the anisotropy is doing the job
    _, _, iso = reconstruct(x, DX, (L, L, L), SurfaceParams(anisotropic=False))
    assert iso is None or iso.euler_number != 2 or len(iso.split(only_watertight=False)) != 1


def _check_meshes(run, frames):
    import trimesh
    for k in frames:
        path = run / "mesh" / f"{k:04d}.ply"
        m = trimesh.load(path, process=True)
        assert m.is_watertight, f"{path} is not closed"
        assert m.is_winding_consistent and m.volume > 0, f"{path} is wound inward (volume {m.volume})"


@pytest.mark.parametrize("scene", ["hydrostatic", "drop", "crown", "sheet", "honey", "blood", "blood-spurt"])
def test_every_builtin_scenes_meshes_are_closed_and_wound_outward(scene, tmp_path):
    from taichi_sheets.runner import RunSettings, run
    res = 24 if scene == "honey" else 16             # honey's 4 mm nozzle is under a cell at 16
    out = run(RunSettings(scene, out=str(tmp_path / scene), dim=3, res=res, frames=2, render=False,
                          progress=False))
    _check_meshes(out, [k for k in (1, 2) if (out / "mesh" / f"{k:04d}.ply").exists()])
    assert (out / "mesh" / "0002.ply").exists()


def test_a_resting_tanks_mesh_is_closed_and_holds_the_tanks_volume(tmp_path):
    """The flat pool of lattice particles puts a whole layer of field nodes exactly on the level:
    the case that was inside out and open (edges of 4-6 faces) in `run hydrostatic --dim 3 --res 32`."""
    import trimesh
    from taichi_sheets.runner import RunSettings, run
    out = run(RunSettings("hydrostatic", out=str(tmp_path / "h"), dim=3, res=32, frames=1, fps=24, render=False,
                          progress=False))
    _check_meshes(out, [1])
    m = trimesh.load(out / "mesh" / "0001.ply")
    assert abs(m.volume - 0.5) < 0.01                 # 1 m × 0.5 m × 1 m of water (the kernels reach past the walls)


def _pool_height_fit(mesh, lam):
    """(RMS mean curvature × d0 of the pool's top, amplitude of its sin(2πx/λ) part in d0)."""
    from taichi_sheets.validation import surface_noise
    k, h = surface_noise(mesh, D0, (L, L, L))
    gx = np.arange(6 * D0, L - 6 * D0, D0)
    X = np.repeat(gx[:, None], h.shape[1], 1)
    ok = np.isfinite(h)
    M = np.stack([np.sin(2 * np.pi * X[ok] / lam), np.cos(2 * np.pi * X[ok] / lam), np.ones(ok.sum())], 1)
    c = np.linalg.lstsq(M, h[ok], rcond=None)[0]
    return k, float(np.hypot(c[0], c[1]) / D0)


def test_mesh_smoothing_takes_out_particle_scale_noise_and_keeps_a_real_wave():
    """A pool whose top layer is uneven as a FLIP surface is (30 % of its particles missing, all jittered
    by ±0.3 d0) reads rough; a wave 20 d0 long and 2 d0 high is a shape, not noise: its curvature is
    known (RMS of ½A k² sin = 0.0698/d0) and it must keep its amplitude."""
    rng = np.random.default_rng(3)
    g = lattice_points()
    pool = g[g[:, 1] < 0.1]
    top = pool[:, 1] > 0.1 - D0
    noisy = pool[~top | (rng.random(len(pool)) > 0.3)]
    noisy = noisy + rng.uniform(-0.3, 0.3, noisy.shape) * D0
    lam, A = 20 * D0, 2 * D0
    wave = g[g[:, 1] < 0.1 + A * np.sin(2 * np.pi * g[:, 0] / lam)]
    rough, amp = {}, {}
    for passes in (0, 30):
        prm = SurfaceParams(mesh_smoothing=passes)
        rough[passes] = _pool_height_fit(reconstruct(noisy, DX, (L, L, L), prm)[2], lam)[0]
        k, amp[passes] = _pool_height_fit(reconstruct(wave, DX, (L, L, L), prm)[2], lam)
    exact = 0.5 * A * (2 * np.pi / lam) ** 2 * D0 / np.sqrt(2)
    # the raw mesh's facets add their own curvature: 0.082 before smoothing, 0.073 after (exact 0.0698)
    assert abs(k / exact - 1) < 0.1, (k, exact)
    # the reconstruction reads the wave 4 % low (1.92 d0 of 2: its kernels); smoothing takes 1 % more (1.90)
    assert abs(amp[0] / 2 - 1) < 0.06 and amp[30] / amp[0] > 0.97, amp
    assert rough[30] < 0.7 * rough[0], rough         # measured 0.040 against 0.070


def test_mesh_smoothing_keeps_drops_and_their_volumes():
    """Spray over a pool: drops 2, 3, 4 and 6 d0 in radius (35 to 901 particles) are each their own
    closed component with and without the Taubin passes; smoothing keeps the volume of every drop of
    ≥ 3 d0 radius within 2 % (measured: 106.4 → 106.5, 271.1 → 272.3, 912.1 → 915.7 d0³). The 2 d0 drop
    is 4 field nodes across: the mesh reads it at 0.71 of its particles' volume and smoothing takes
    14 % more (24.9 → 21.5 d0³); it must still be there. (Drops of 1–4 particles fall below the
    field's iso-level at any smoothing: the mesher's resolution, d0.)"""
    g = lattice_points()
    parts, radii = [g[g[:, 1] < 0.05]], (2.0, 3.0, 4.0, 6.0)
    for i, r in enumerate(radii):
        c = np.array([0.04 + 0.07 * i, 0.15, 0.15]) + 0.25 * D0
        parts.append(g[np.linalg.norm(g - c, axis=1) <= r * D0 + 1e-9])
    x = np.concatenate(parts)
    vol = {}
    for passes in (0, 30):
        m = reconstruct(x, DX, (L, L, L), SurfaceParams(mesh_smoothing=passes))[2]
        comps = sorted(m.split(only_watertight=False), key=lambda p: p.bounds[0][0] + p.bounds[0][1])
        assert len(comps) == 1 + len(radii) and all(p.is_watertight and p.volume > 0 for p in comps)
        vol[passes] = np.array([p.volume for p in comps[1:]]) / D0 ** 3
    n = np.array([len(p) for p in parts[1:]])
    assert np.all(np.abs(vol[0][1:] / n[1:] - 1) < 0.08), (vol[0], n)   # 0.933, 0.997, 1.012
    assert np.all(np.abs(vol[30][1:] / vol[0][1:] - 1) < 0.02), vol
    assert vol[30][0] > 0.8 * vol[0][0], vol


@pytest.mark.parametrize("advection", [
    "leapfrog",
    pytest.param("trapezoid", marks=[pytest.mark.slow, pytest.mark.xfail(strict=True, reason="the default "
                 "time integration adds energy to the pool: it sloshes to the lid (measured below)")])])
def test_the_drop_scenes_pool_settles_into_a_smooth_surface(advection, tmp_path):
    """Known answer: liquid left alone in a tank comes to rest with a flat top (water's ν damps a 10 cm
    tank's sloshing over tens of seconds, so some slosh remains, but nothing at the particle scale).
    `run drop` at res 24, 2.0–2.5 s after the drop fell (the splash is over by 0.5 s): the meshes' RMS
    curvature × d0 (`surface_noise`, 30 Taubin passes) measured 0.033 / 0.031 / 0.026 at 2.0 / 2.25 /
    2.5 s (0.053 / 0.044 / 0.041 without smoothing), the highest particle 4.2 cm (the pool is 3 cm
    deep). With the trapezoid integration (the solver's default; the scene asks for the leapfrog)
    1.62 / 0.47 / 0.14, the liquid at the 10 cm lid, RMS speed 0.05–0.13 m/s; at res 32 over 3–4 s
    0.31 vs 0.037 (0.20 at session 9, before the mesh smoothing).
    The scene samples adaptively since session 22: 0.042 / 0.039 / 0.049 smoothed (0.064 / 0.056 / 0.073
    raw), against 0.034 / 0.029 / 0.030 with `adaptive.enabled=false` (res 32: 0.049 / 0.041 / 0.044 vs
    0.035 / 0.028 / 0.029; with `adaptive.split_depth=2` 0.033 / 0.026 / 0.026, but 10x the late merges)."""
    from taichi_sheets.pictures import read_positions
    from taichi_sheets.runner import RunSettings, run
    from taichi_sheets.surface import Reconstructor
    from taichi_sheets.validation import surface_noise
    out = run(RunSettings("drop", out=str(tmp_path / "d"), res=24, frames=120, fps=48, render=False, mesh=False,
                          progress=False, sets={"advection": advection}))
    size, dx = 0.1, 0.1 / 24
    rough, top = {}, []
    for passes in (0, 30):
        rec = Reconstructor(dx, (size,) * 3, SurfaceParams(mesh_smoothing=passes))
        for f in (96, 108, 120):
            # merged particles (the scene samples adaptively) as the unit particles they stand for, as run meshes them
            x = np.ascontiguousarray(read_positions(out / "particles" / f"{f:04d}.ply", 3), np.float32)
            rough.setdefault(passes, []).append(surface_noise(rec(x, True)[2], 0.5 * dx, (size,) * 3)[0])
            top.append(float(x[:, 1].max()))
    print(advection, rough, max(top))
    assert max(top) < 0.6 * size, top                   # no liquid thrown up the walls
    assert max(rough[30]) < 0.06, rough                 # calm at the particle scale
    assert np.mean(rough[30]) < 0.85 * np.mean(rough[0]), rough   # and the smoothing is part of it

"""Adaptive sampling (Ando Alg. 2, SPEC §3): merge deep, split near the surface."""
import math

import numpy as np
import pytest

from taichi_sheets import transfer
from taichi_sheets.adaptive import unit_points
from taichi_sheets.config import SolverParams, apply_overrides
from taichi_sheets.grid import AIR, LIQUID, Grid
from taichi_sheets.neighbors import CellSort
from taichi_sheets.particles import Particles
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.scenes import load_scene
from taichi_sheets.shapes import Box
from taichi_sheets.solver import Simulation

ON = {"adaptive.enabled": "true"}


def _totals(sim):
    d = sim.p.numpy()
    m = d["m"].astype(np.float64)
    return dict(mass=m.sum(), momentum=(m[:, None] * d["v"]).sum(0), centre=(m[:, None] * d["x"]).sum(0) / m.sum(),
                level=int(d["level"][m > 0].sum()), n=len(m), speed=float((m * np.linalg.norm(d["v"], axis=1)).sum()))


@pytest.mark.parametrize("dim", [2, 3])
def test_merging_then_splitting_conserves_mass_momentum_and_the_centre_of_mass(dim):
    """Alg. 2 driven by hand: every cell marked liquid (so all but the walls' band is deep) merges
    round after round up to ℓ_max; then every cell marked air splits all of them back into unit
    particles. Mass, momentum and the mass centre stay to f32 round-off, Σℓ exactly."""
    L = 0.1
    box = Box((0.0,) * dim, (L,) * dim)
    prm = apply_overrides(SolverParams(), ON)
    sim = Simulation(Scene("block", dim, (L,) * dim, liquids=[LiquidBody(box)]), prm, res=12 if dim == 3 else 16)
    rng = np.random.default_rng(1)
    n = sim.p.n
    sim.p.v.from_numpy(np.concatenate([rng.normal(0, 1, (n, dim)), np.zeros((sim.p.capacity - n, dim))]).astype(np.float32))
    sim.p.x.from_numpy(np.concatenate([sim.p.x.to_numpy()[:n] + rng.uniform(-0.2, 0.2, (n, dim)) * sim.d0,
                                       np.zeros((sim.p.capacity - n, dim))]).astype(np.float32))
    ad, cells, g = sim.adaptive, sim.cells_sort, sim.grid
    t0 = _totals(sim)
    g.ctype.from_numpy(np.full(g.nc, LIQUID, np.int32))
    total_merged = 0
    for _ in range(6):
        cells.sort(sim.p)
        merged, split = ad.resample(sim.p, cells)
        assert split == 0
        cells.sort(sim.p, dead=merged)
        total_merged += merged
    t1 = _totals(sim)
    levels = ad.level_counts(sim.p)
    assert max(levels) == ad.lmax and total_merged == t0["n"] - t1["n"]
    unit = levels.get(1, 0)  # the walls' band (2 cells) stays unit
    per = (t0["n"] - unit) / (t1["n"] - unit)
    assert per >= 0.6 * ad.lmax, (per, levels)  # base particles per merged one after 6 rounds: measured 3.3 of 4 (2D)
    g.ctype.from_numpy(np.full(g.nc, AIR, np.int32))
    cells.sort(sim.p)
    merged, split = ad.resample(sim.p, cells)
    cells.sort(sim.p, dead=merged)
    t2 = _totals(sim)
    assert merged == 0 and split == t1["n"] - levels.get(1, 0)
    assert ad.level_counts(sim.p) == {1: t0["n"]}
    for t in (t1, t2):
        assert t["level"] == t0["n"]
        assert abs(t["mass"] - t0["mass"]) <= 1e-6 * t0["mass"]
        assert np.all(np.abs(t["momentum"] - t0["momentum"]) <= 1e-5 * t0["speed"]), (t["momentum"], t0["momentum"])
        assert np.all(np.abs(t["centre"] - t0["centre"]) <= 1e-5 * L)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_merged_particles_p2g_weights_cover_its_radius(dim):
    """One level-ℓ_max particle: P2G must reach every face within its support 1.4·Δx·ℓ^(1/d) and its
    Eq. 15 mass must cover the cube of side 2r it stands for (2^d cells' worth). With the unit
    stencil (level_max = 1, what `substep` passed before) the support would be cut: `CellSort.check`
    (the largest level against the stencil's) refuses it."""
    res = (12,) * dim
    dx = 0.1 / 12
    g = Grid(dim, res, dx)
    cells = CellSort(dim, res, dx)
    p = Particles(dim, 16)
    lmax = 2 ** dim
    x0 = np.array([0.5 * 12 * dx + 0.23 * dx, 0.5 * 12 * dx - 0.31 * dx, 0.5 * 12 * dx + 0.07 * dx][:dim])
    p.add(x0[None], np.ones((1, dim)), m=float(lmax), level=lmax)
    cells.sort(p)
    h = 1.4 * dx * lmax ** (1.0 / dim)

    def covered(level_max):
        transfer.p2g(p, cells, g, 1.4, False, level_max=level_max)
        uw = g.uw.to_numpy()
        ok = True
        for a in range(dim):
            idx = np.stack(np.meshgrid(*[np.arange(r + 1) for r in res], indexing="ij"), -1).astype(float)
            pos = (idx + 0.5) * dx
            pos[..., a] -= 0.5 * dx
            inside = np.linalg.norm(pos - x0, axis=-1) < 0.999 * h
            ok &= bool(np.all(uw[..., a][inside] > 0))
        return ok, g.cmass.to_numpy()

    ok, cm = covered(lmax)
    assert ok
    assert abs(cm.sum() - lmax) < 1e-5 and np.count_nonzero(cm > 1e-6) == 3 ** dim
    assert cm.max() <= lmax / 2 ** dim + 1e-6  # spread (≤ ½ of the cube per axis in a cell), not a point
    from taichi_sheets.errors import SortError
    with pytest.raises(SortError, match=f"level {lmax} but the stencil covers level 1"):
        covered(1)  # the unit stencil would cut the support: the sort's invariant check refuses it


@pytest.mark.parametrize("dim,res", [(2, 32), (3, 16)])
def test_a_tank_with_adaptive_sampling_stays_at_rest_with_fewer_particles(dim, res):
    """The hydrostatic tank (16 / 8 cells deep): the deep zone merges, the tank stays at rest within
    the bound of the non-adaptive test (2e-6 m/s), volume and mass exact."""
    scene = load_scene("hydrostatic", dim)
    sim = Simulation(scene, apply_overrides(SolverParams(), ON), res=res)
    n0, m0 = sim.p.n, sim.p.total_mass()
    top = 0.0
    for _ in range(20):
        st = sim.step(0.1)
        top = max(top, st["max_speed"])
    assert top <= 2e-6, top
    assert abs(st["volume"] - sim.pressure.V0) / sim.pressure.V0 <= 1e-6
    assert sim.p.total_mass() == m0
    assert sim.p.n < (0.55 if dim == 2 else 0.8) * n0, (sim.p.n, n0, st["n_per_level"])


def test_levels_above_eight_move_particles_past_p2gs_slabs_and_the_solver_sorts_again():
    """ℓ_max = 27 in 3D: a merged particle's radius, and so the correction's move, reaches 1.5 Δx,
    past the cell P2G's slabs allow; the solver sorts again before P2G (without, `CellSort.check`
    refuses) and the tank stays at rest with its mass exact."""
    scene = load_scene("hydrostatic", 3)
    sim = Simulation(scene, apply_overrides(SolverParams(), {**ON, "adaptive.level_max": "27"}), res=16)
    m0 = sim.p.total_mass()
    top, levels = 0.0, 1
    for _ in range(12):
        st = sim.step(0.1)
        top = max(top, st["max_speed"])
        levels = max(levels, max(int(k) for k, v in st["n_per_level"].items() if v))
    assert levels > 8, st["n_per_level"]
    assert top <= 2e-6, top
    assert abs(sim.p.total_mass() - m0) <= 1e-6 * m0


def test_the_dam_break_front_with_adaptive_sampling_is_within_one_percent_of_without():
    """2D, 12 cells per a, to T = 3, each side the mean of five runs at CFL 0.9 / 0.95 / 1 / 1.05 / 1.1: one
    run's front at this resolution moves by about 1 % with the time step alone (with and without, run by
    run, 0.4–1.2 % apart at worst, 0.9 % on average; before session 23's correction wall rule 0.5–1.3 %,
    and the single CFL-1 pair this test once ran read 0.9 %, now 1.14 %). The means measured 0.47 / 0.54 /
    0.75 % apart (T = 1, 2, 3); 41 % fewer particles at the end. The volume drifts more: −1.06 % against
    −0.13 % (the open part of issue 15)."""
    from taichi_sheets.validation import dam_break_front
    cfls = ("0.9", "0.95", "1.0", "1.05", "1.1")
    refs = [dam_break_front(12, (1.0, 2.0, 3.0), params=apply_overrides(SolverParams(), {"cfl": c})) for c in cfls]
    adas = [dam_break_front(12, (1.0, 2.0, 3.0), params=apply_overrides(SolverParams(), {"cfl": c, **ON}))
            for c in cfls]
    ref, ada = np.mean([r["Z"] for r in refs], axis=0), np.mean([r["Z"] for r in adas], axis=0)
    print(ref, ada)
    assert np.all(np.abs(ada - ref) <= 0.01 * ref), (ref, ada)
    assert abs(adas[2]["volume_change"]) <= 0.015, (refs[2]["volume_change"], adas[2]["volume_change"])


def test_unit_points_keep_the_count_and_the_centre():
    x = np.array([[0.5, 0.5, 0.5], [0.1, 0.2, 0.3]])
    pts = unit_points(x, np.array([8, 1]), 0.01, 3)
    assert len(pts) == 9 and np.allclose(pts[0], x[1])  # unit particles first, as they were
    assert np.allclose(pts[1:].mean(0), x[0])
    assert math.isclose(np.linalg.norm(pts[1:] - x[0], axis=1).max(), 0.01 * math.sqrt(3) / 2)  # a 2³ lattice at d0


def test_a_resumed_adaptive_run_is_the_same_run():
    """The zones come from the last classification, which travels in the checkpoint (without it every
    merged particle would split on the first substep after a resume): 3 frames, save, 3 more in a new
    Simulation = 6 frames in one, bit for bit."""
    scene = load_scene("dam-break", 2, {"a": "0.146", "length": "3", "height": "2.2"})
    prm = apply_overrides(SolverParams(), ON)
    a = Simulation(scene, prm, res=30)
    for _ in range(6):
        a.step(1 / 50)
    b = Simulation(scene, prm, res=30)
    for _ in range(3):
        b.step(1 / 50)
    c = Simulation(scene, prm, res=30)
    c.load_state(b.state())
    for _ in range(3):
        st = c.step(1 / 50)
    assert max(st["n_per_level"]) > 1
    for k in ("x", "v", "m", "level"):
        assert np.array_equal(a.p.numpy()[k], c.p.numpy()[k]), k


def test_a_cache_frame_of_an_adaptive_run_reads_back_as_the_unit_particles_it_stands_for(tmp_path):
    """`render DIR` meshes a cache's particles: a merged particle (radius d0·ℓ^(1/3)) must come back as ℓ
    points, or a deep pool would mesh with holes."""
    from taichi_sheets import io as cache
    from taichi_sheets.pictures import read_frame
    d0 = 0.001
    x = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02]])
    cache.write_ply(tmp_path / "0001.ply", x, np.zeros_like(x), np.array([d0, 2 * d0]), np.array([1.0, 8.0]),
                    np.zeros(2, np.int32))
    liq, bubbles = read_frame(tmp_path / "0001.ply", 3)
    assert len(liq) == 9 and bubbles is None
    assert np.allclose(liq[1:].mean(0), x[1], atol=1e-6)


def test_a_resumed_apic_run_with_adaptive_sampling_is_the_same_run():
    """APIC's C_p (`transfer=apic`) travels through the sort, merges, splits and the checkpoint: 3 + 3 frames
    in two Simulations equal 6 in one, bit for bit, with mass exact (merges and splits on)."""
    scene = load_scene("dam-break", 2, {"a": "0.146", "length": "3", "height": "2.2"})
    prm = apply_overrides(SolverParams(), {**ON, "transfer": "apic", "advection": "leapfrog"})
    a = Simulation(scene, prm, res=30)
    m0 = a.p.total_mass()
    for _ in range(6):
        a.step(1 / 50)
    b = Simulation(scene, prm, res=30)
    for _ in range(3):
        b.step(1 / 50)
    assert "p_c" in b.state()
    c = Simulation(scene, prm, res=30)
    c.load_state(b.state())
    for _ in range(3):
        st = c.step(1 / 50)
    assert max(st["n_per_level"]) > 1
    for k in ("x", "v", "m", "level", "c"):
        assert np.array_equal(a.p.numpy()[k], c.p.numpy()[k]), k
    assert np.abs(a.p.numpy()["c"]).max() > 0.1  # the dam break's shear: C_p is carried, not zero
    assert abs(a.p.total_mass() - m0) <= 1e-9 * m0

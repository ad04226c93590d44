"""Thin sheets: anisotropy (Eq. 17–20), insertion and removal (Alg. 1, Eq. 21–24), mass
bookkeeping, the position correction, and the sheet scenes' behaviour."""
import dataclasses

import numpy as np
import pytest

from taichi_sheets.config import CorrectionParams, SheetParams, SolverParams, SurfaceTensionParams
from taichi_sheets.grid import Grid
from taichi_sheets.neighbors import CellSort
from taichi_sheets.particles import INSERTED, SURFACE, THIN, Particles
from taichi_sheets.scenes import load_scene
from taichi_sheets.anisotropy import Anisotropy
from taichi_sheets.sheets import Sheets
from taichi_sheets.solver import Simulation
from taichi_sheets.validation import free_sheet

# these tests measure the sheet method alone; tension and sheets together: test_surface_tension.py
NO_TENSION = SurfaceTensionParams(enabled="false")

DX = 0.01
D0 = 0.5 * DX


def analysed(x, v=None, res=24, dim=3, params=SheetParams(), solids=()):
    grid = Grid(dim, (res,) * dim, DX, solids)
    p = Particles(dim, 2 * len(x) + 64)
    p.add(x, np.zeros_like(x) if v is None else v)
    cells = CellSort(dim, grid.res, DX)
    cells.sort(p)
    sh = Sheets(dim, grid, params, Anisotropy(dim, grid, params))
    sh.aniso.analyse(p, cells)
    return p, cells, sh


def lattice(n, spacing, centre, dim=3):
    ax = (np.arange(n) - (n - 1) / 2) * spacing
    pts = np.stack(np.meshgrid(*([ax] * dim), indexing="ij"), -1).reshape(-1, dim)
    return pts + np.asarray(centre)


def plane(n, spacing, centre, normal_axis=1):
    ax = (np.arange(n) - (n - 1) / 2) * spacing
    a, b = np.meshgrid(ax, ax, indexing="ij")
    pts = np.zeros((a.size, 3))
    others = [k for k in range(3) if k != normal_axis]
    pts[:, others[0]], pts[:, others[1]] = a.ravel(), b.ravel()
    return pts + np.asarray(centre)


def test_plane_is_flat_and_thin():
    c = np.full(3, 12 * DX)
    x = plane(25, D0, c)
    p, _, sh = analysed(x)
    d = p.numpy()
    centre = np.linalg.norm(d["x"] - c, axis=1) < 4 * D0
    assert np.all(d["flags"][centre] & THIN)
    assert np.all(d["stretch"][centre, 2] < 1e-4)                         # σ3 ≈ 0
    assert np.allclose(d["stretch"][centre, 1], 1.0, atol=0.05)          # σ2 ≈ σ1 in the plane
    normal = d["axes"][centre][:, :, 2]                                  # smallest axis = the normal
    assert np.allclose(np.abs(normal[:, 1]), 1.0, atol=1e-3)


def test_sparse_isotropic_lattice_has_equal_sigma_and_block_interior_is_not_thin():
    c = np.full(3, 12 * DX)
    x = lattice(11, 2 * D0, c)          # 1/8 of the full density: every particle is at the "surface"
    p, _, _ = analysed(x)
    d = p.numpy()
    centre = np.linalg.norm(d["x"] - c, axis=1) < 2 * D0
    assert np.all(d["flags"][centre] & SURFACE) and not np.any(d["flags"][centre] & THIN)
    assert np.allclose(d["stretch"][centre], 1.0, atol=1e-3)              # σ1 = σ2 = σ3
    x = lattice(16, D0, c)              # a full block: thin nowhere, surface only at its faces
    p, _, sh = analysed(x)
    d = p.numpy()
    inner = np.max(np.abs(d["x"] - c), axis=1) < 4 * D0 - 1e-9
    assert not np.any(d["flags"] & THIN)
    assert not np.any(d["flags"][inner] & SURFACE)
    assert np.all(sh.aniso.rho.to_numpy()[: p.n][inner] > 0.9)


def test_pool_on_the_floor_is_neither_surface_nor_thin_at_the_walls():
    """Walls are mirrored: a film three particles deep on the floor is a film, not a sheet."""
    n = 24 * 2
    ax = (np.arange(n) + 0.5) * D0
    a, b, y = np.meshgrid(ax, ax, (np.arange(6) + 0.5) * D0, indexing="ij")
    x = np.stack([a.ravel(), y.ravel(), b.ravel()], -1)
    p, _, sh = analysed(x)
    d = p.numpy()
    assert not np.any(d["flags"] & THIN)
    bottom = d["x"][:, 1] < D0
    assert not np.any(d["flags"][bottom] & SURFACE)


def _gap_sheet(sign):
    """A one-layer sheet in the xz plane split along x = c by a gap of 3 d0, its halves moving
    apart (sign = +1) or together (−1) at 0.5 m/s."""
    c = 12 * DX
    x = plane(31, D0, (c, c, c))
    x = x[np.abs(x[:, 0] - c) > 1.0 * D0]
    v = np.zeros_like(x)
    v[:, 0] = sign * 0.5 * np.sign(x[:, 0] - c)
    return x, v, c


def _corrected(x, level_max=1, solids=()):
    """One position correction at the largest relaxation step (dt·k = 0.1) on analysed particles:
    the displacements, and the analysed state before the move."""
    from taichi_sheets.correction import Correction
    p, cells, sh = analysed(x, solids=solids)
    before = p.numpy()
    nrm = sh.aniso.nrm.to_numpy()[: p.n]
    p.level_max = level_max  # > 1 takes the general (per-pair tested) spring loop
    c = Correction(3, sh.grid, CorrectionParams())
    c.apply(p, cells, sh.aniso.nrm, 0.1 / CorrectionParams().stiffness)
    return c.dxc.to_numpy()[: p.n], before, nrm


def test_the_springs_soften_only_where_viscosity_damps_the_particle_noise():
    from taichi_sheets.correction import Correction
    g = Grid(3, (16, 16, 16), 5e-4)
    k = CorrectionParams().stiffness
    assert Correction(3, g, CorrectionParams()).stiffness(1.0) == k                   # water: no viscous solve
    honey = Correction(3, g, CorrectionParams(), 1400.0, 50.0)
    assert honey.stiffness(0.1) == pytest.approx(k * 1400.0 * 0.1 * 5e-4 / 50.0)       # Re_Δ = 1.4e-3
    assert honey.stiffness(1e5) == k                                                  # Re_Δ ≥ 1: all of it
    assert Correction(3, g, CorrectionParams(reynolds_limited=False), 1400.0, 50.0).stiffness(0.1) == k


def test_correction_spreads_a_clump_adds_no_volume_and_keeps_a_sheet_flat():
    rng = np.random.default_rng(4)
    # a block resting on the floor, jittered, with one pair pushed to 0.4·d0 apart
    x = lattice(10, D0, [12 * DX, 0, 12 * DX])
    x[:, 1] += 4.5 * D0 + 0.5 * D0
    x += rng.uniform(-0.15 * D0, 0.15 * D0, x.shape)
    a, b = 455, 456  # neighbours along z in the block's middle
    mid = 0.5 * (x[a] + x[b])
    x[a], x[b] = mid - [0, 0, 0.2 * D0], mid + [0, 0, 0.2 * D0]
    dxc, before, nrm = _corrected(x)
    xs = before["x"]
    ia = int(np.argmin(np.linalg.norm(xs - x[a], axis=1)))
    ib = int(np.argmin(np.linalg.norm(xs - x[b], axis=1)))
    assert np.linalg.norm((xs[ib] + dxc[ib]) - (xs[ia] + dxc[ia])) > 0.45 * D0   # pushed apart
    assert np.abs(dxc).max() <= D0 + 1e-9                                         # capped at r
    surf = (before["flags"] & SURFACE) != 0
    assert surf.sum() > 100
    out = np.einsum("ij,ij->i", dxc[surf], nrm[surf])
    assert out.max() <= 1e-5 * np.abs(dxc).max(), out.max()                        # nothing moves outward
    # the unit-level fast loop and the general loop give the same springs
    dxc2, _, _ = _corrected(x, level_max=2)
    assert np.allclose(dxc, dxc2, atol=1e-6 * D0)
    # a thin sheet, jittered in its plane, is smoothed in the plane and not pushed apart
    y = plane(21, D0, np.full(3, 12 * DX))
    y += rng.uniform(-0.3 * D0, 0.3 * D0, y.shape) * [1, 0.1, 1]
    dxs, bs, _ = _corrected(y)
    thin = (bs["flags"] & THIN) != 0
    assert thin.sum() > 200 and np.abs(dxs[thin]).max() > 1e-3 * D0
    normal = bs["axes"][thin][:, :, 2]
    assert np.abs(np.einsum("ij,ij->i", dxs[thin], normal)).max() < 1e-4 * np.abs(dxs[thin]).max()


def test_the_correction_pushes_no_particle_into_a_domain_wall():
    """A jittered block in the corner of floor and side wall: the springs of particles within r = d0 of a
    wall have no neighbours beyond it, so their sum points into the wall; that component goes (the wall is
    a mirror plane), the rest stays. Without the rule the floor row moved down and a capillary wave's
    surface particles were pushed into its walls (a bump grew two cells from each)."""
    rng = np.random.default_rng(7)
    x = lattice(10, D0, [0, 0, 12 * DX])
    x[:, :2] += 5 * D0                                  # rows from 0.5·d0 off the floor and the x = 0 wall
    x += rng.uniform(-0.3 * D0, 0.3 * D0, x.shape) * [1, 1, 1]
    dxc, before, _ = _corrected(x)
    xs = before["x"]
    for a in (0, 1):
        near = xs[:, a] < D0
        assert near.sum() >= 50
        assert dxc[near, a].min() >= -1e-6 * D0, (a, dxc[near, a].min())     # nothing into the wall
        assert np.abs(dxc[near, 2]).max() > 1e-3 * D0                      # along it they still move
    assert np.abs(dxc).max() > 1e-2 * D0


@pytest.mark.parametrize("level_max", [1, 2])
def test_the_correction_pushes_no_particle_into_a_collider(level_max):
    """A jittered block resting on a box collider in mid-domain: within r of the box, the component of
    the correction into it goes (as at a domain wall), the rest stays; both spring loops (unit
    particles in pairs, and the general one)."""
    from taichi_sheets.scene import Solid
    from taichi_sheets.shapes import Box
    box = Box((4 * DX, 4 * DX, 4 * DX), (20 * DX, 8 * DX, 20 * DX))
    rng = np.random.default_rng(3)
    x = lattice(10, D0, [12 * DX, 8 * DX + 5 * D0, 12 * DX])
    x += rng.uniform(-0.3 * D0, 0.3 * D0, x.shape)
    x[:, 1] = np.maximum(x[:, 1], 8 * DX + 0.05 * D0)     # none inside the box
    dxc, before, _ = _corrected(x, level_max, solids=[Solid(box)])
    near = before["x"][:, 1] < 8 * DX + D0                # within r = d0 of the box's top (its normal: +y)
    assert near.sum() >= 50
    assert dxc[near, 1].min() >= -1e-6 * D0, dxc[near, 1].min()   # nothing into the collider
    assert np.abs(dxc[near][:, [0, 2]]).max() > 1e-3 * D0         # along it they still move
    assert np.abs(dxc).max() > 1e-2 * D0


def test_insertion_fills_a_separating_gap_and_never_an_approaching_one():
    x, v, c = _gap_sheet(+1)
    p, cells, sh = analysed(x, v)
    m0 = p.total_mass()
    k = sh.select(p, cells)
    sh.append(p)
    d = p.numpy()
    new = d["x"][d["flags"] & INSERTED > 0]
    assert k > 0 and len(new) == k
    assert np.all(np.abs(new[:, 0] - c) < 1.6 * D0)       # in the gap (midpoints of the pairs across it)
    gap_rows = np.unique(np.round(new[:, 2] / D0))
    assert len(gap_rows) >= 20                            # along the whole gap
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(new).query(new, k=2)
    assert dist[:, 1].min() >= 0.8 * D0 - 1e-7             # Poisson-disk (Eq. 21–22)
    assert abs(p.total_mass() - m0) < 1e-5 * m0           # 1/3 splits conserve mass
    # the thinning without the candidates' sort (few candidates) accepts the same ones
    import taichi_sheets.sheets as sheets_mod
    p, cells, sh = analysed(x, v)
    accepted = {}
    for limit in (0, 10 ** 9):
        old, sheets_mod.BRUTE_CANDIDATES = sheets_mod.BRUTE_CANDIDATES, limit
        try:
            assert sh.select(p, cells) == k
        finally:
            sheets_mod.BRUTE_CANDIDATES = old
        c_ = sh.cand
        acc = sh.cacc.to_numpy()[: c_.n].astype(bool)
        accepted[limit] = set(zip(c_.pi.to_numpy()[: c_.n][acc], c_.pj.to_numpy()[: c_.n][acc]))
    assert accepted[0] == accepted[10 ** 9] and len(accepted[0]) == k
    x, v, c = _gap_sheet(-1)
    p, cells, sh = analysed(x, v)
    assert sh.select(p, cells) == 0                       # approaching: nothing inserted


def _splash(dim=2, res=32, **sheet_kw):
    sc = load_scene("crown", dim=dim)
    prm = SolverParams(sheets=SheetParams(**sheet_kw), surface_tension=NO_TENSION)
    return Simulation(sc, prm, res=res)


def test_mass_is_exact_across_insertion_and_removal_and_runs_reproduce():
    sims = [_splash(res=48), _splash(res=48)]
    m0 = sims[0].p.total_mass()
    tot_ins = tot_rem = 0
    for f in range(10):
        st = [s.step(1 / 1000.0) for s in sims]
        tot_ins += st[0]["n_inserted"]
        tot_rem += st[0]["n_removed"]
    assert tot_ins > 10 and tot_rem > 2, (tot_ins, tot_rem)
    assert abs(sims[0].p.total_mass() - m0) < 1e-6 * m0
    a, b = sims[0].p.numpy(), sims[1].p.numpy()
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["m"], b["m"])


def test_skipped_particles_are_interior_and_the_gathered_density_is_eq12():
    """The coarse cell density skips only particles well inside: none near the densities of sheets
    (ρ < 0.6; a one-layer sheet reads ≈ 0.2), and almost none (< 0.2 %) at or below α_∂Ω. The
    gathered densities (fused, and the band's shared 4-particle gathers) match a plain
    one-particle Eq. 12 gather away from the walls, and skipping changes no flag but those few."""
    import taichi_sheets.anisotropy as S
    from taichi_sheets.density import Density
    sim = Simulation(load_scene("drop", dim=3), SolverParams(surface_tension=NO_TENSION), res=24)
    for f in range(4):   # the drop has hit the pool
        sim.step(1 / 48.0)
    sim.cells_sort.sort(sim.p)
    d = sim.p.numpy()
    flags0 = d["flags"].copy()
    sim.anisotropy.analyse(sim.p, sim.cells_sort, exact=True)   # everyone gathered: Eq. 12 everywhere
    n = sim.p.n
    rho = sim.anisotropy.rho.to_numpy()[:n].copy()
    fl_exact = sim.p.flags.to_numpy()[:n].copy()
    ref = Density(3, sim.dx).compute(sim.p, sim.cells_sort, sim.grid).to_numpy()[:n]  # no wall images
    h = sim.anisotropy.h
    away = np.all((d["x"] > h) & (d["x"] < np.array(sim.grid.size) - h), axis=1)
    assert away.sum() > 1000
    assert np.abs(rho[away] - ref[away]).max() < 1e-5
    res = np.array(sim.cells)
    co = sim.anisotropy.coarse.to_numpy()[: res.prod()].reshape(res[::-1])  # [z, y, x]
    g = np.clip(d["x"] / sim.dx - 0.5, 0, res - 1)       # the kernel's multilinear read at x_i
    base = np.minimum(np.floor(g).astype(int), res - 2)
    fr = g - base
    c = 0.0
    for o in np.ndindex(2, 2, 2):
        w = np.prod(np.where(np.array(o) == 1, fr, 1 - fr), axis=1)
        J = base + np.array(o)
        c = c + w * co[J[:, 2], J[:, 1], J[:, 0]]
    skipped = c >= S.SKIP_COARSE
    assert skipped.mean() > 0.2
    assert rho[skipped].min() > 0.6
    missed = skipped & (rho <= sim.params.sheets.alpha_surface)
    assert missed.mean() < 2e-3
    sim.p.flags.from_numpy(np.concatenate([flags0, sim.p.flags.to_numpy()[n:]]))
    sim.anisotropy.analyse(sim.p, sim.cells_sort)
    rho_n = sim.anisotropy.rho.to_numpy()[:n]
    fl_n = sim.p.flags.to_numpy()[:n]
    assert np.abs(rho_n[~skipped] - rho[~skipped]).max() < 1e-6
    assert np.array_equal(fl_n[~missed], fl_exact[~missed])


@pytest.mark.parametrize("scene,dim,res,frames", [("crown", 3, 24, 8), ("crown", 2, 64, 8), ("drop", 3, 16, 6)])
def test_the_fast_anisotropy_tiers_match_the_plain_reference(scene, dim, res, frames):
    """`Anisotropy.analyse` (coarse skip, fused and grouped gathers, walls compiled apart) against
    `Anisotropy.reference` (every pair, every wall image, Eq. 12 and 17–20 as written) on a crown
    (a film on the floor: the walls' images decide SURFACE and THIN there; inserted particles' nearest
    neighbours) and on a drop with merged particles. With nothing skipped they agree to float32
    rounding; with the skip, flags differ only where a skipped particle was surface (≤ 0.2 %)."""
    sc = load_scene(scene, dim=dim)
    sim = Simulation(sc, SolverParams(), res=res)
    for _ in range(frames):
        sim.step(1 / sc.fps)
    p, an = sim.p, sim.anisotropy
    sim.cells_sort.sort(p, dead=sim._dead)
    sim._dead, n = 0, p.n
    flags0 = p.flags.to_numpy()
    keep = SURFACE | THIN

    def run(how):
        p.flags.from_numpy(flags0)
        how()
        return (an.rho.to_numpy()[:n].copy(), p.flags.to_numpy()[:n] & keep, p.stretch.to_numpy()[:n],
                p.axes.to_numpy()[:n], an.nrm.to_numpy()[:n], an.near_d2.to_numpy()[:n], flags0[:n] & INSERTED > 0)

    ref = run(lambda: an.reference(p))
    fast = run(lambda: an.analyse(p, sim.cells_sort, exact=True))
    surf = ref[1] & SURFACE > 0
    assert surf.sum() > 200 and surf.mean() < 0.9
    assert np.abs(fast[0] - ref[0]).max() < 1e-5
    assert np.array_equal(fast[1], ref[1])

    def shape(r):  # axes diag(σ/σ1) axesᵀ: free of the eigenvectors' signs and of equal eigenvalues
        return np.einsum("nij,nj,nkj->nik", r[3][surf], r[2][surf], r[3][surf])
    assert np.abs(shape(fast) - shape(ref)).max() < 1e-5
    assert np.abs(fast[4][surf] - ref[4][surf]).max() < 1e-5
    ins = ref[6]
    if scene == "crown" and dim == 3:
        assert ins.sum() > 100
    assert np.allclose(fast[5][ins], ref[5][ins], rtol=1e-6)   # Eq. 24's nearest, for the inserted
    default = run(lambda: an.analyse(p, sim.cells_sort))
    skipped = np.abs(default[0] - ref[0]) > 1e-5
    assert ref[0][skipped].min() > 0.6 if skipped.any() else True
    differ = default[1] != ref[1]
    assert np.all(skipped[differ]) and differ.mean() <= 2e-3


def _free_sheet(insert: bool, correction: bool = True, steps: int = 60):
    """validation.free_sheet at res 32 (Δx = DX): a free one-layer disc stretching radially with nothing
    feeding it (the validate case `sheet_coverage` reads the same function)."""
    return free_sheet(32, insert, correction, steps)


def test_unsupported_sheet_tears_without_insertion_is_held_with_it_and_still_ruptures():
    off = _free_sheet(False, steps=26)
    on = _free_sheet(True, steps=60)
    assert off[25][1] < 0.6 and on[25][1] > 0.95          # at t = 0.26 s (area ×6.4): held only with insertion
    n = [k for t, cov, k in on]
    assert max(n[50:]) <= 1.02 * n[50] and max(n) < 5 * n[0]   # min_mass caps the splitting ...
    assert on[-1][1] < 0.8 and on[-1][1] < on[40][1] - 0.1     # ... so the stretching sheet tears


def test_sheet_scene_particle_count_stays_bounded():
    sc = load_scene("sheet", dim=3)
    sim = Simulation(sc, SolverParams(surface_tension=NO_TENSION), res=20)
    steps, counts = 0, []
    while steps < 500:
        st = sim.step(1 / sc.fps)
        steps += st["substeps"]
        counts.append((st["n_particles"], st["n_emitted"], st["n_inserted"], st["n_removed"]))
    n, emitted = counts[-1][0], counts[-1][1]
    assert sum(c[2] for c in counts) > 0
    assert n <= 1.5 * max(emitted, 1)                       # insertions bounded by removals/rupture


def test_bad_sheet_parameters_name_themselves():
    from taichi_sheets.config import apply_overrides
    from taichi_sheets.errors import ConfigError
    with pytest.raises(ConfigError, match=r"sheets.beta_max = 9.0 is out of range: valid range \[1.0, 4.0\] d0"):
        apply_overrides(SolverParams(), {"sheets.beta_max": "9"})
    prm = apply_overrides(SolverParams(), {"sheets.enabled": "false", "correction.enabled": "off"})
    assert prm.sheets.enabled is False and prm.correction.enabled is False
    assert dataclasses.asdict(prm)["sheets"]["beta_min"] == 0.8


def test_the_sort_invariant_check_fires_when_a_stage_moves_particles_too_far():
    """SPEC §14: gathers need the sorted snapshot itself, P2G's slabs a cell of declared drift at
    most, measured against the bins; a stage that moves particles further than it declares, or
    without declaring, is caught before P2G scatters them into the wrong slab."""
    from taichi_sheets import transfer
    from taichi_sheets.errors import SortError
    sim = _splash(dim=2, res=48)
    sim.step(1 / 1000.0)
    p, cs, g, dx = sim.p, sim.cells_sort, sim.grid, sim.dx

    def fresh():
        cs.sort(p, dead=sim._dead)
        sim._dead = 0
        return p.x.to_numpy()

    def p2g():
        transfer.p2g(p, cs, g, 1.4, False)

    x = fresh()
    p2g()                                                  # as sorted: fine
    shift = np.zeros_like(x)
    shift[: p.n, 0] = 0.4 * dx
    p.x.from_numpy(x + shift)
    cs.moved_by(0.5 * dx, "a test stage")
    p2g()                                                  # within the declared half cell: fine
    with pytest.raises(SortError, match="a test stage"):
        sim.anisotropy.analyse(p, cs)                      # a gather needs the snapshot itself
    x = fresh()
    far = x.copy()
    far[7, 0] += 2.5 * dx
    p.x.from_numpy(far)
    cs.moved_by(0.5 * dx, "a test stage")
    with pytest.raises(SortError, match="further than it declared"):
        p2g()
    x = fresh()
    p.x.from_numpy(x + 2.0 * shift)                        # 0.8 Δx, undeclared: some cross a cell
    with pytest.raises(SortError, match="cells from the cell it was sorted into"):
        p2g()
    fresh()
    cs.moved_by(1.5 * dx, "a test stage")
    with pytest.raises(SortError, match="declared to move up to"):
        p2g()
    fresh()
    cs.stale("advection")
    with pytest.raises(SortError, match="advection"):
        p2g()


@pytest.mark.parametrize("dim,res", [(2, 48), (3, 24)])
def test_p2g_after_the_sheet_stage_needs_no_second_sort(dim, res):
    """The sheet stage moves particles (at most one radius, d0) and appends the inserted ones
    without re-sorting: P2G then scatters the moved ones in wider slabs and the appended ones
    after them. The grid it makes is the one a fresh sort gives (to round-off: the sums run in
    another order)."""
    from taichi_sheets import transfer
    sim = _splash(dim=dim, res=res)
    p, cs, g = sim.p, sim.cells_sort, sim.grid
    for _ in range(16):  # frames, until the crown wall thins and takes insertions
        sim.step(1 / 1000.0)
        cs.sort(p, dead=sim._dead)
        sim._dead = 0
        n0 = p.n
        x0 = p.x.to_numpy()[:n0].copy()
        sim._preserve_sheets(0.5 * sim.dt_limit())
        if p.n > n0:
            break
    assert p.n > n0, "no insertion to test"
    moved = np.linalg.norm(p.x.to_numpy()[:n0] - x0, axis=1)
    assert 0 < moved.max() <= sim.d0 * (1 + 1e-5)
    assert cs.n_sorted == n0 and cs.reach() == 1   # declared by the correction
    transfer.p2g(p, cs, g, 1.4, False)
    got = [a.to_numpy().copy() for a in (g.u, g.uw, g.cmass, g.rho)]
    cs.sort(p, dead=sim._dead)
    sim._dead = 0
    transfer.p2g(p, cs, g, 1.4, False)
    for a, b in zip(got, (g.u, g.uw, g.cmass, g.rho)):
        b = b.to_numpy()
        assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max()

"""Sorting, P2G/G2P and the pressure projection on cases whose answers are known."""
import math

import numpy as np
import pytest

from taichi_sheets import transfer
from taichi_sheets.config import PressureParams, SolverParams
from taichi_sheets.neighbors import CellSort
from taichi_sheets.particles import DEAD, Particles
from taichi_sheets.scenes import load_scene
from taichi_sheets.solver import Simulation
from taichi_sheets.validation import manufactured_poisson


@pytest.mark.parametrize("dim", [2, 3])
def test_sort_orders_by_cell_and_keeps_attributes(dim):
    rng = np.random.default_rng(1)
    res, dx = (7, 5, 6)[:dim], 0.1
    x = rng.uniform(0, 1, (3000, dim)) * np.array(res) * dx
    p = Particles(dim, 4000)
    p.affine = True  # transfer=apic: the sort moves C_p too
    c = np.arange(3000, dtype=np.float32)[:, None, None] * np.ones((dim, dim), np.float32)  # APIC's C_p
    p.add(x, np.zeros_like(x), m=np.arange(3000, dtype=np.float32), c=c)
    cs = CellSort(dim, res, dx)
    cs.sort(p)
    d = p.numpy()
    cell = np.floor(d["x"] / dx).astype(int)
    flat = cell[:, 0] + res[0] * cell[:, 1] + (res[0] * res[1] * cell[:, 2] if dim == 3 else 0)
    assert np.all(np.diff(flat) >= 0)
    start = cs.start.to_numpy()[: cs.nc + 1]
    assert start[-1] == 3000 and np.all(np.bincount(flat, minlength=np.prod(res)) == np.diff(start))
    orig = d["m"].astype(int)  # mass carried the original index
    assert np.allclose(d["x"], x[orig].astype(np.float32))
    assert np.array_equal(d["c"], c[orig])
    for c in np.unique(flat):  # stable within a cell: reproducible runs
        assert np.all(np.diff(orig[flat == c]) > 0)
    # particles flagged DEAD are dropped by the next sort (the sort is the compaction)
    d["flags"] = np.where(d["m"] % 3 == 0, DEAD, 0).astype(np.int32)
    p.load(d)
    cs.sort(p, dead=int((d["flags"] == DEAD).sum()))
    kept = p.numpy()
    assert p.n == 2000 and np.all(kept["m"] % 3 != 0) and np.all(kept["flags"] == 0)


def _lattice_sim(dim, res, velocity):
    scene = load_scene("hydrostatic", dim, {"depth": "0.75"})  # tank full to the top
    sim = Simulation(scene, SolverParams(), res=res)
    x = sim.p.numpy()["x"].astype(np.float64)
    sim.p.load(dict(x=x, v=velocity(x), m=np.ones(len(x)), level=np.ones(len(x), int), flags=np.zeros(len(x), int)))
    return sim, x


@pytest.mark.parametrize("dim", [2, 3])
def test_p2g_g2p_reproduces_uniform_and_linear_fields(dim):
    A = np.array([[0.3, -0.2, 0.1], [0.5, 0.1, -0.4], [0.2, 0.3, 0.2]])[:dim, :dim]
    b = np.array([0.7, -1.1, 0.4])[:dim]
    for field in (lambda x: np.broadcast_to(b, x.shape).copy(), lambda x: x @ A.T + b):
        sim, _ = _lattice_sim(dim, 16 if dim == 2 else 12, field)
        sim.cells_sort.sort(sim.p)
        transfer.p2g(sim.p, sim.cells_sort, sim.grid, 1.4, False)
        sim.grid.u_old.copy_from(sim.grid.u)
        transfer.g2p(sim.p, sim.grid, 0.0)  # PIC: particles take the grid's interpolated value
        d = sim.p.numpy()
        xs = d["x"].astype(np.float64)
        interior = np.all((xs > 2 * sim.dx) & (xs < sim.grid.size - 2 * sim.dx), axis=1)
        err = np.abs(d["v"][interior] - field(xs[interior])).max()
        assert err < 2e-5 * (1 + np.abs(A).sum()), err


def test_projection_leaves_liquid_divergence_free():
    scene = load_scene("dam-break", 2)
    # volume control asks for a small uniform divergence on purpose; test the bare projection
    sim = Simulation(scene, SolverParams(pressure=PressureParams(tol=1e-6, volume_correction=False)), res=48, seed=3)
    d = sim.p.numpy()
    rng = np.random.default_rng(0)
    d["v"] = rng.normal(0, 1.0, d["v"].shape).astype(np.float32)  # a rough field to project
    sim.p.load(d)
    sim._speed = float(np.linalg.norm(d["v"], axis=1).max())
    for _ in range(3):
        sim.substep(1e-3)
        umax = float(np.abs(sim.grid.u.to_numpy()).max())
        div = sim.pressure.max_divergence() / sim.dx  # 1/s
        assert div <= 1e-5 * umax / sim.dx, (div, umax / sim.dx)


def _manufactured_error(n, dim=2):
    r = manufactured_poisson(n, dim)
    return r["max_error"], r["iters"]


def test_pressure_solve_converges_at_second_order():
    # (at 128 cells the f32 matrix coefficients set an error floor near 6e-5 and the order drops)
    errs = [_manufactured_error(n)[0] for n in (16, 32, 64)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    print("manufactured free-surface Poisson: max errors", errs, "observed orders", orders)
    assert min(orders) > 1.8, orders


def test_multigrid_iterations_grow_slowly_with_resolution():
    it = [_manufactured_error(n)[1] for n in (32, 64, 128)]
    print("MGPCG iterations to 1e-12 relative residual at 32, 64, 128:", it)
    assert it[2] < 2.0 * it[0] and it[2] < 80, it


@pytest.mark.parametrize("dim", [2, 3])
def test_the_one_launch_pressure_solve_is_the_python_loops_to_rounding(dim):
    """On a small grid the whole multigrid-preconditioned CG runs in one kernel (linsolve/serial.py) instead
    of five launches per iteration from cg.PCG's Python loop; a dam break stepped both ways ends with the
    same particles to float32 rounding (both solves a substep: the projection and the density correction's),
    so the one-launch path changes only the cost. The pressure (f64) agrees to 1e-12 within a solve: the
    kernel's α and β are divided under LLVM's fast math (1-ulp differences), the Python loop's in IEEE.
    Rarely such a difference rounds a face velocity to the neighbouring float32, and the flow carries it
    on: until session 23 this run had none and ended bit for bit; since the position correction's wall rule
    moved its particles, one face velocity in its 18th substep differs by 1 ulp, and at 0.15 s the
    particles are 1.6e-6·Δx and 2e-7·max|v| apart (2D; 3D still bit for bit). Sensitive: β × (1 + 10⁻⁶)
    in the kernel already changed the particles (tried, before session 23)."""
    runs = []
    for one_launch in (True, False):
        scene = load_scene("dam-break", dim, {"length": "3.0"})
        sim = Simulation(scene, SolverParams(), res=48 if dim == 2 else 18)
        sim.pressure.one_launch = one_launch
        sim.step(0.15)
        assert sim.pressure.last["iters"] > 0
        d = sim.p.numpy()
        runs.append((d["x"], d["v"], sim.pressure.q.to_numpy()))
    (x1, v1, q1), (x2, v2, q2) = runs
    assert x1.shape == x2.shape
    assert np.abs(x1 - x2).max() <= 1e-5 * sim.dx and np.abs(v1 - v2).max() <= 1e-5 * np.abs(v2).max(), (
        np.abs(x1 - x2).max() / sim.dx, np.abs(v1 - v2).max() / np.abs(v2).max())
    assert np.abs(q1 - q2).max() <= 1e-5 * np.abs(q2).max(), np.abs(q1 - q2).max() / np.abs(q2).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_particle_density_reads_one_inside_and_half_at_a_flat_surface(dim):
    from taichi_sheets.density import Density
    scene = load_scene("hydrostatic", dim)  # half-full tank: a flat free surface at y = depth
    sim = Simulation(scene, res=16 if dim == 2 else 12)
    sim.cells_sort.sort(sim.p)
    rho = Density(dim, sim.dx).compute(sim.p, sim.cells_sort, sim.grid).to_numpy()[: sim.p.n]
    xs = sim.p.numpy()["x"]
    away = np.all((xs > 2 * sim.dx) & (xs < sim.grid.size - 2 * sim.dx), axis=1)
    deep = away & (xs[:, 1] < scene.params["depth"] - 2 * sim.dx)
    top = away & (xs[:, 1] > scene.params["depth"] - 0.5 * sim.d0 - 1e-6)
    assert np.allclose(rho[deep], 1.0, atol=1e-5)
    assert 0.5 < rho[top].mean() < 0.75  # the top layer sees about half a kernel of neighbours


def test_side_by_side_vcycles_give_what_each_gives_alone():
    """The coupled (Stokes) solve's preconditioner runs the three velocity hierarchies' serial levels in
    one launch, one thread each (multigrid._mg_tail; with the pressure's beside them, _mg_tail2); each
    component's M⁻¹b is the one its hierarchy gives alone, bit for bit."""
    from taichi_sheets.config import apply_overrides
    from taichi_sheets.linsolve.multigrid import ActiveRows, vcycle
    scene = load_scene("honey", 3)
    sim = Simulation(scene, apply_overrides(SolverParams(), scene.solver), res=24)
    sim.step(0.3)  # the rope is out of the nozzle
    v = sim.viscosity
    arrays = (v.mg_mtype, v.mg_diag, v.mg_wlo, v.mg_x, v.mg_b, v.mg_r)
    unknown = v.mg_mtype.to_numpy() == 1
    assert all(unknown[lv[0][0]:lv[0][0] + int(np.prod(lv[0][1]))].sum() > 50 for lv in v.mg_levels)
    b = np.random.default_rng(3).normal(size=unknown.size).astype(np.float32) * unknown

    def M(active):
        active.build(v.mg_mtype, v.mg_x, v.mg_r)
        v.mg_b.from_numpy(b)
        vcycle(3, arrays, 60_000, 2, 0.67, 30, active, gs=True)
        return v.mg_x.to_numpy()

    together = M(ActiveRows(*v.mg_levels))
    for lv in v.mg_levels:
        lo, hi = lv[0][0], lv[-1][0] + int(np.prod(lv[-1][1]))
        alone = M(ActiveRows(lv))
        assert np.abs(alone[lo:hi]).max() > 0
        assert np.array_equal(alone[lo:hi], together[lo:hi])
    # two sets of hierarchies in one launch (multigrid._mg_tail2, a Stokes solve's velocity beside its
    # pressure): here u, v as one set and w as the other, on the same arrays (disjoint levels)
    first, second = ActiveRows(*v.mg_levels[:2]), ActiveRows(v.mg_levels[2])
    first.build(v.mg_mtype, v.mg_x, v.mg_r)
    second.build(v.mg_mtype, v.mg_x, v.mg_r)
    v.mg_b.from_numpy(b)
    vcycle(3, arrays, 60_000, 2, 0.67, 30, first, gs=True, also=(arrays, 60_000, 2, 0.67, 30, second, True))
    assert np.array_equal(v.mg_x.to_numpy(), together)


@pytest.mark.parametrize("smoother", ["gauss-seidel", "jacobi"])
def test_vcycle_is_symmetric_and_its_gpu_loop_matches_the_cpu_one(smoother):
    """CG needs a symmetric preconditioner: u·M v = v·M u for the V-cycle M (Gauss–Seidel sweeps red then
    black before the coarse correction, black then red after; red then black after as well breaks it:
    1.5e-2 relative, measured; symmetric: 4e-8). The per-cell (GPU) loop and the per-row (CPU) loop give
    the same M bit for bit."""
    prm = SolverParams(pressure=PressureParams(mg_smoother=smoother))
    sim = Simulation(load_scene("crown", 3), prm, res=32)
    for _ in range(3):
        sim.substep(sim.dt_limit())
    pr = sim.pressure
    pr.assemble(sim.last_dt, 0.0, 0.0)
    pr._build_levels()
    nc = sim.grid.nc
    liquid = pr.mtype.to_numpy()[:nc] == 1
    rng = np.random.default_rng(1)

    def M(vec, flat=False):
        mb = pr.mb.to_numpy()
        mb[:nc] = np.where(liquid, vec, 0.0)
        pr.mb.from_numpy(mb)
        pr.atomic_backend = flat
        pr._vcycle()
        pr.atomic_backend = False
        return pr.mx.to_numpy()[:nc].astype(np.float64)

    u, v = (rng.normal(size=nc) * liquid for _ in range(2))
    Mu, Mv = M(u), M(v)
    asym = abs(u @ Mv - v @ Mu) / abs(u @ Mv)
    print(smoother, "liquid cells", int(liquid.sum()), "relative asymmetry", asym, "u·Mu", u @ Mu)
    assert asym < 1e-5, asym
    assert u @ Mu > 0
    assert np.array_equal(M(u, flat=True), Mu)


def test_minres_solves_a_saddle_point_system_that_cg_cannot():
    """[[A, G], [Gᵀ, 0]] is symmetric but indefinite (the coupled Stokes step's form): preconditioned
    MINRES with the SPD block diagonal (diag A, diag GᵀA⁻¹G) reaches the exact solution."""
    import taichi as ti
    from taichi_sheets.linsolve.minres import MINRES
    rng = np.random.default_rng(3)
    nu, nq = 40, 12
    B = rng.standard_normal((nu, nu))
    A = B @ B.T / nu + np.eye(nu)
    G = rng.standard_normal((nu, nq))
    K = np.block([[A, G], [G.T, np.zeros((nq, nq))]])
    assert np.linalg.eigvalsh(K).min() < 0 < np.linalg.eigvalsh(K).max()  # indefinite
    S = G.T @ np.linalg.solve(A, G)
    m = np.concatenate([1.0 / np.diag(A), 1.0 / np.diag(S)])
    b = rng.standard_normal(nu + nq)
    solver = MINRES(nu + nq)
    solver.b.from_numpy(b)

    def apply(s, As):
        As.from_numpy(K @ s.to_numpy())

    def precond(r, z):
        rr = r.to_numpy()
        z.from_numpy(m * rr)
        return float(rr @ (m * rr))

    iters, ratio = solver.solve(apply, precond, 1e-12, 500)
    x = solver.x.to_numpy()
    exact = np.linalg.solve(K, b)
    print("MINRES iterations", iters, "ratio", ratio, "error", np.abs(x - exact).max())
    assert ratio <= 1e-12 and iters < 200
    assert np.abs(x - exact).max() <= 1e-8 * np.abs(exact).max()
    x0 = ti.ndarray(ti.f64, nu + nq)                       # from a guess: the same answer
    x0.from_numpy(exact + 1e-3 * rng.standard_normal(nu + nq))
    solver.solve(apply, precond, 1e-12, 500, x0=x0)
    assert np.abs(solver.x.to_numpy() - exact).max() <= 1e-8 * np.abs(exact).max()

    def broken(s, As):                                      # a NaN in the operator is reported, not hidden
        As.from_numpy(np.full(nu + nq, np.nan))
    solver.solve(broken, precond, 1e-12, 500)
    assert np.isnan(solver.norm)

    # the same system with its unknowns at two spans of a longer vector (the Stokes solve's velocity and
    # pressure boxes): the solve visits only those; its work vectors start as NaN and the operator and
    # preconditioner leave the other indices alone, so reading one anywhere would show
    pad = 30
    idx = np.r_[7:7 + nu, nu + 20:nu + 20 + nq]
    big = MINRES(nu + nq + pad)
    for vec in big._v:
        vec.from_numpy(np.full(big.n, np.nan))
    bb = np.zeros(big.n)
    bb[idx] = b
    big.b.from_numpy(bb)

    def apply_big(s, As):
        out = As.to_numpy()
        out[idx] = K @ s.to_numpy()[idx]
        As.from_numpy(out)

    def precond_big(r, z):
        rr, out = r.to_numpy()[idx], z.to_numpy()
        out[idx] = m * rr
        z.from_numpy(out)
        return float(rr @ (m * rr))

    it2, _ = big.solve(apply_big, precond_big, 1e-12, 500, spans=((7, 7 + nu), (nu + 20, nu + 20 + nq)))
    xb = big.x.to_numpy()
    assert it2 == iters and np.abs(xb[idx] - exact).max() <= 1e-8 * np.abs(exact).max()
    assert not np.isnan(xb).any() and not xb[np.setdiff1d(np.arange(big.n), idx)].any()
    for vec in big._v:                                      # from a guess too: every work vector ends clean
        vec.from_numpy(np.full(big.n, np.nan))
    xg = np.zeros(big.n)
    xg[idx] = exact + 1e-3 * rng.standard_normal(nu + nq)
    guess = ti.ndarray(ti.f64, big.n)
    guess.from_numpy(xg)
    big.solve(apply_big, precond_big, 1e-12, 500, x0=guess, spans=((7, 7 + nu), (nu + 20, nu + 20 + nq)))
    assert np.abs(big.x.to_numpy()[idx] - exact).max() <= 1e-8 * np.abs(exact).max()
    assert not any(np.isnan(vec.to_numpy()).any() for vec in big._v)
    with pytest.raises(ValueError, match="spans"):
        big.solve(apply_big, precond_big, 1e-12, 5, spans=((7, 7 + nu), (5, 9)))


@pytest.mark.parametrize("dim", [2, 3])
def test_apic_transfers_a_linear_field_exactly_from_scattered_particles(dim):
    """APIC (`transfer = apic`, Jiang et al. 2015): particles at random positions carrying a linear field
    v = A·x + b with C_p = A deposit exactly A·x_f + b on every face (the weighted mean of each particle's
    own linear field at the face); G2P then returns v_p and C_p = A. The plain FLIP/PIC deposit of the same
    particles averages A·x_p and is off by the weights' lopsidedness (the test fails without the affine term)."""
    A = np.array([[0.3, -0.2, 0.1], [0.5, 0.1, -0.4], [0.2, 0.3, 0.2]])[:dim, :dim]
    b = np.array([0.7, -1.1, 0.4])[:dim]
    sim, x = _lattice_sim(dim, 16 if dim == 2 else 12, lambda x: x @ A.T + b)
    sim.p.affine = True
    rng = np.random.default_rng(3)
    x = np.clip(x + rng.uniform(-0.5, 0.5, x.shape) * 0.5 * sim.dx, 1e-4, np.array(sim.grid.size) - 1e-4)
    v = x @ A.T + b
    lo, hi = x.min(0) + 2 * sim.dx, x.max(0) - 2 * sim.dx  # faces and particles well inside the liquid
    errs = {}
    for affine in (False, True):
        sim.p.load(dict(x=x, v=v, m=np.ones(len(x)), level=np.ones(len(x), int), flags=np.zeros(len(x), int),
                        c=np.broadcast_to(A, (len(x), dim, dim))))
        sim.cells_sort.sort(sim.p)
        transfer.p2g(sim.p, sim.cells_sort, sim.grid, 1.4, False, affine=affine)
        u = sim.grid.u.to_numpy()
        e = 0.0
        for a in range(dim):
            n = [sim.grid.res[k] + (1 if k == a else 0) for k in range(dim)]
            idx = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, dim)
            xf = (idx + 0.5) * sim.dx
            xf[:, a] -= 0.5 * sim.dx
            inner = np.all((xf > lo) & (xf < hi), axis=1)
            got = u[tuple(idx[inner].T)][:, a]
            e = max(e, float(np.abs(got - (xf[inner] @ A.T + b)[:, a]).max()))
        errs[affine] = e
        if affine:
            sim.grid.u_old.copy_from(sim.grid.u)
            sim.p.load(dict(x=x, v=np.zeros_like(v), m=np.ones(len(x)), level=np.ones(len(x), int),
                            flags=np.zeros(len(x), int)))
            transfer.g2p(sim.p, sim.grid, 0.0, affine=True)
            d = sim.p.numpy()
            xs = d["x"].astype(np.float64)
            interior = np.all((xs > lo + sim.dx) & (xs < hi - sim.dx), axis=1)
            assert np.abs(d["v"][interior] - (xs[interior] @ A.T + b)).max() < 2e-5
            assert np.abs(d["c"][interior] - A).max() < 2e-4
    print(errs)
    assert errs[True] < 2e-5, errs
    assert errs[False] > 1e-3, errs  # the plain deposit is off by ~|A|·Δx·(jitter): what APIC removes


def test_a_cell_emptied_amid_liquid_stays_liquid_and_spray_stays_air():
    """Eq. 15 (mass ≥ α_L of a full cell) or the density level set ρ ≥ ½: a 3D tank whose particles have
    left one interior cell empty (FLIP's shear does this along the dam break's floor) keeps that cell
    liquid (as air it took p = 0 and the liquid packed into it: the 2D dam break lost 4 % of its volume
    by T = 3 at CFL 3, 0.65 % with the rule); a lone particle in the air (⅛ of a cell's mass, under
    α_L = 0.2; ρ ≈ 0.05 at most) stays air."""
    from taichi_sheets.grid import AIR, LIQUID, classify
    scene = load_scene("hydrostatic", 3, {"depth": "0.5"})
    sim = Simulation(scene, SolverParams(), res=12)
    x = sim.p.numpy()["x"].astype(float)
    cell = np.floor(x / sim.dx).astype(int)
    hole = (6, 1, 6)
    keep = ~np.all(cell == hole, axis=1)
    size = np.array(sim.grid.size)
    lone = np.array([[0.3, 0.85, 0.4]]) * size
    x = np.concatenate([x[keep], lone])
    n = len(x)
    sim.p.load(dict(x=x, v=np.zeros_like(x), m=np.ones(n), level=np.ones(n, int), flags=np.zeros(n, int)))
    sim.cells_sort.sort(sim.p)
    transfer.p2g(sim.p, sim.cells_sort, sim.grid, 1.4, False)
    classify(sim.grid, 0.2)
    r = sim.grid.res
    ct = sim.grid.ctype.to_numpy().reshape(r[2], r[1], r[0]).T
    cm = sim.grid.cmass.to_numpy().reshape(r[2], r[1], r[0]).T
    lc = tuple(np.floor(lone[0] / sim.dx).astype(int))
    assert np.count_nonzero(keep) < len(keep) and cm[hole] == 0.0 and ct[hole] == LIQUID
    assert cm[lc] > 0 and ct[lc] == AIR

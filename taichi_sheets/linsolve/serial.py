"""Multigrid-preconditioned CG in one kernel launch, for a grid small enough that every loop of the
solve runs serially anyway (SPEC §9).

On the CPU a launch costs ~0.1–0.3 ms of Python (binding a dozen ndarrays), more than a small level's
sweeps: the 2D dam break (80×35 cells) spent 15 of a substep's 34 ms launching the five kernels of each
CG iteration (`cg.PCG` in its rows mode: the V-cycle's serial tail, z ← M⁻¹r with r·z, A s with s·As,
the step, the direction). Here the same iteration runs inside one kernel, with the same arithmetic in
the same order (the per-row partial sums added in row order, as `block_total` adds them; `multigrid._tail`
for the V-cycle), so the result is `PCG.solve`'s bit for bit (tested); `cg.PCG` stays the one CG for
everything else, and `PressureSolver.solve` takes this path only where PCG's loops and every V-cycle
level would run serially.
"""
import taichi as ti

from ..funcs import ivec3
from .cg import _row_index, _step_at
from .multigrid import LIQUID, _tail, row_cell


@ti.func
def stencil64(dim: ti.template(), res, diag: ti.template(), wlo: ti.template(), s: ti.template(), c, I):
    """(A s)_c in f64 for the unknown c at I of the finest level (the matrix in f32, as the V-cycle has it)."""
    y = ti.cast(diag[c], ti.f64) * s[c]
    stride = 1
    for a in ti.static(range(dim)):
        if I[a] >= 1:
            y -= ti.cast(wlo[c][a], ti.f64) * s[c - stride]
        if I[a] + 1 < res[a]:
            y -= ti.cast(wlo[c + stride][a], ti.f64) * s[c + stride]
        stride *= res[a]
    return y


@ti.func
def precond_row(res, mx: ti.template(), z: ti.template(), r: ti.template(), row):
    """z ← the V-cycle's f32 result in f64 along one x-row; returns the row's share of r·z."""
    acc = ti.cast(0.0, ti.f64)
    for i in range(res[0]):
        c = row * res[0] + i
        z[c] = ti.cast(mx[c], ti.f64)
        acc += r[c] * z[c]
    return acc


@ti.func
def apply_row(dim: ti.template(), res, mtype: ti.template(), diag: ti.template(), wlo: ti.template(),
              s: ti.template(), As: ti.template(), row):
    """As ← A s along one x-row (the coordinates from the row: no divisions); returns its share of s·As."""
    I = row_cell(dim, res, row)
    acc = ti.cast(0.0, ti.f64)
    for i in range(res[0]):
        I[0] = i
        c = row * res[0] + i
        y = ti.cast(0.0, ti.f64)
        if mtype[c] == LIQUID:
            y = stencil64(dim, res, diag, wlo, s, c, I)
        As[c] = y
        acc += s[c] * y
    return acc


@ti.func
def _precond(dim: ti.template(), gs: ti.template(), nu: ti.template(), res, hier: ti.template(), geo: ti.template(),
             rows: ti.template(), ext: ti.template(), count: ti.template(), mtype: ti.template(), diag: ti.template(),
             wlo: ti.template(), mx: ti.template(), mb: ti.template(), mr: ti.template(), omega, scale, coarse_sweeps,
             r: ti.template(), z: ti.template(), nrow):
    """z ← M⁻¹r (one V-cycle of mb, r's f32 copy), return r·z (the rows' shares added in row order, as
    `block_total` adds `_precond_dot_rows`' partial sums)."""
    _tail(dim, gs, nu, 0, hier, geo, rows, ext, count, mtype, diag, wlo, mx, mb, mr, omega, scale, coarse_sweeps)
    tot = ti.cast(0.0, ti.f64)
    for k in range(nrow):
        tot += precond_row(res, mx, z, r, rows[k])
    return tot


@ti.func
def _apply(dim: ti.template(), res, mtype: ti.template(), diag: ti.template(), wlo: ti.template(), s: ti.template(),
           As: ti.template(), rows: ti.template(), nrow):
    """As ← A s on the listed rows, return s·As (the rows' shares added in row order)."""
    tot = ti.cast(0.0, ti.f64)
    for k in range(nrow):
        tot += apply_row(dim, res, mtype, diag, wlo, s, As, rows[k])
    return tot


@ti.kernel
def _pcg(dim: ti.template(), gs: ti.template(), nu: ti.template(), res: ivec3, mtype: ti.types.ndarray(),
         diag: ti.types.ndarray(), wlo: ti.types.ndarray(), mx: ti.types.ndarray(), mb: ti.types.ndarray(),
         mr: ti.types.ndarray(), hier: ti.types.ndarray(), geo: ti.types.ndarray(), rows: ti.types.ndarray(),
         ext: ti.types.ndarray(), count: ti.types.ndarray(), omega: ti.f32, scale: ti.f32, coarse_sweeps: ti.i32,
         b: ti.types.ndarray(), q: ti.types.ndarray(), r: ti.types.ndarray(), s: ti.types.ndarray(),
         z: ti.types.ndarray(), As: ti.types.ndarray(), nrow: ti.i32, nc: ti.i32, tol_abs: ti.f64,
         max_iters: ti.i32) -> ti.types.vector(2, ti.f64):
    """`PCG.solve(rows=...)` with `vcycle`'s serial tail as M⁻¹: (iterations, max|r|)."""
    out = ti.Vector([0.0, 0.0], dt=ti.f64)
    ti.loop_config(serialize=True)
    for _ in range(1):
        nx = res[0]
        n = nrow * nx
        for c in range(nc):
            q[c] = 0.0
        rmax = ti.cast(0.0, ti.f64)
        for k in range(n):
            c = _row_index(rows, nx, k)
            r[c] = b[c]
            mb[c] = ti.cast(b[c], ti.f32)
            rmax = ti.max(rmax, ti.abs(b[c]))
        it = 0
        if not rmax <= tol_abs:
            rho = _precond(dim, gs, nu, res, hier, geo, rows, ext, count, mtype, diag, wlo, mx, mb, mr, omega, scale,
                           coarse_sweeps, r, z, nrow)
            for k in range(n):
                c = _row_index(rows, nx, k)
                s[c] = z[c] + 0.0 * s[c]
            it = 1
            while it <= max_iters:
                sAs = _apply(dim, res, mtype, diag, wlo, s, As, rows, nrow)
                if not (sAs > 0.0 and rho > 0.0) or not ti.abs(sAs) < 1e308:
                    break  # converged to round-off (or lost positivity): keep the best iterate
                alpha = rho / sAs
                rmax = 0.0
                for k in range(n):
                    rmax = ti.max(rmax, _step_at(q, r, s, As, mb, alpha, _row_index(rows, nx, k)))
                if rmax <= tol_abs:
                    break
                rho_new = _precond(dim, gs, nu, res, hier, geo, rows, ext, count, mtype, diag, wlo, mx, mb, mr, omega,
                                   scale, coarse_sweeps, r, z, nrow)
                beta = rho_new / rho
                for k in range(n):
                    c = _row_index(rows, nx, k)
                    s[c] = z[c] + beta * s[c]
                rho = rho_new
                it += 1
            it = ti.min(it, max_iters)
        out = ti.Vector([ti.cast(it, ti.f64), rmax], dt=ti.f64)
    return out


def pcg(dim: int, cycle: tuple, cg, res, nrow: int, nc: int, tol_abs: float, max_iters: int) -> tuple[int, float]:
    """Solve A q = b (cg's arrays: b in, q out) to max|r| ≤ tol_abs from q = 0, on `cycle`'s finest
    level (`PressureSolver.cycle()`: its rows list the unknowns' x-rows, `nrow` of them); return
    (iterations, max|r|). r32 is the V-cycle's own mb (level 0), as PressureSolver's PCG has it."""
    (mtype, diag, wlo, mx, mb, mr), _, nu, omega, coarse_sweeps, active, gs = cycle
    active._serial_from([0])
    out = _pcg(dim, bool(gs), nu, res, mtype, diag, wlo, mx, mb, mr, active.hier, active.geo, active.rows, active.ext,
               active.count, omega, 4.0 / 2 ** dim, coarse_sweeps, cg.b, cg.q, cg.r, cg.s, cg.z, cg.As, nrow, nc,
               tol_abs, max_iters)
    return int(out[0]), float(out[1])

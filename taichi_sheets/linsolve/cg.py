"""Preconditioned conjugate gradients on persistent arrays (SPEC §9: `ti.linalg.MatrixFreeCG`
costs ~0.4 s per call in overhead, so the loop runs in Python over a few fused kernels).

Vectors are flat f64 ndarrays of length n, allocated once. Sums are blocked (serial within blocks
of BLOCK, then a serial pass over the block sums), so a solve is reproducible bit for bit.
"""

import math

import taichi as ti

from ..funcs import block_total

BLOCK = 1024


@ti.kernel
def _start(par: ti.template(), b: ti.types.ndarray(), q: ti.types.ndarray(), r: ti.types.ndarray(),
           r32: ti.types.ndarray(), lo: ti.i32, hi: ti.i32) -> ti.f64:
    """q ← 0, r ← b (and its f32 copy for a single-precision preconditioner); return max|b|."""
    out = ti.cast(0.0, ti.f64)
    ti.loop_config(serialize=not par)
    for c in range(lo, hi):
        q[c] = 0.0
        r[c] = b[c]
        r32[c] = ti.cast(b[c], ti.f32)
        ti.atomic_max(out, ti.abs(b[c]))
    return out


@ti.kernel
def _start_from(par: ti.template(), b: ti.types.ndarray(), x0: ti.types.ndarray(), Ax0: ti.types.ndarray(),
                q: ti.types.ndarray(), r: ti.types.ndarray(), r32: ti.types.ndarray(), lo: ti.i32,
                hi: ti.i32) -> ti.f64:
    """q ← x0, r ← b − A x0 (and its f32 copy); return max|r|."""
    out = ti.cast(0.0, ti.f64)
    ti.loop_config(serialize=not par)
    for c in range(lo, hi):
        q[c] = x0[c]
        r[c] = b[c] - Ax0[c]
        r32[c] = ti.cast(r[c], ti.f32)
        ti.atomic_max(out, ti.abs(r[c]))
    return out


@ti.func
def _step_at(q: ti.template(), r: ti.template(), s: ti.template(), As: ti.template(), r32: ti.template(), alpha, c):
    """q += α s, r −= α As (and r's f32 copy) at c; return |r_c|."""
    q[c] += alpha * s[c]
    r[c] -= alpha * As[c]
    r32[c] = ti.cast(r[c], ti.f32)
    return ti.abs(r[c])


@ti.kernel
def _step(par: ti.template(), q: ti.types.ndarray(), r: ti.types.ndarray(), s: ti.types.ndarray(),
          As: ti.types.ndarray(), r32: ti.types.ndarray(), alpha: ti.f64, lo: ti.i32, hi: ti.i32) -> ti.f64:
    """q += α s, r −= α As (and r's f32 copy); return max|r|."""
    out = ti.cast(0.0, ti.f64)
    ti.loop_config(serialize=not par)
    for c in range(lo, hi):
        ti.atomic_max(out, _step_at(q, r, s, As, r32, alpha, c))
    return out


@ti.kernel
def _direction(par: ti.template(), s: ti.types.ndarray(), z: ti.types.ndarray(), beta: ti.f64, lo: ti.i32,
               hi: ti.i32):
    ti.loop_config(serialize=not par)
    for c in range(lo, hi):
        s[c] = z[c] + beta * s[c]


@ti.func
def _row_index(rows: ti.template(), nx, k):
    return rows[k // nx] * nx + k % nx


@ti.kernel
def _start_rows(b: ti.types.ndarray(), q: ti.types.ndarray(), r: ti.types.ndarray(), r32: ti.types.ndarray(),
                rows: ti.types.ndarray(), nrow: ti.i32, nx: ti.i32) -> ti.f64:
    """`_start` on the cells of the listed x-rows only (q is cleared everywhere by the caller)."""
    out = ti.cast(0.0, ti.f64)
    for k in range(nrow * nx):
        c = _row_index(rows, nx, k)
        r[c] = b[c]
        r32[c] = ti.cast(b[c], ti.f32)
        ti.atomic_max(out, ti.abs(b[c]))
    return out


@ti.kernel
def _step_rows(q: ti.types.ndarray(), r: ti.types.ndarray(), s: ti.types.ndarray(), As: ti.types.ndarray(),
               r32: ti.types.ndarray(), alpha: ti.f64, rows: ti.types.ndarray(), nrow: ti.i32, nx: ti.i32) -> ti.f64:
    out = ti.cast(0.0, ti.f64)
    for k in range(nrow * nx):
        ti.atomic_max(out, _step_at(q, r, s, As, r32, alpha, _row_index(rows, nx, k)))
    return out


@ti.kernel
def _direction_rows(s: ti.types.ndarray(), z: ti.types.ndarray(), beta: ti.f64, rows: ti.types.ndarray(),
                    nrow: ti.i32, nx: ti.i32):
    for k in range(nrow * nx):
        c = _row_index(rows, nx, k)
        s[c] = z[c] + beta * s[c]


@ti.kernel
def _jacobi(par: ti.template(), r: ti.types.ndarray(), diag: ti.types.ndarray(), z: ti.types.ndarray(),
            lo: ti.i32, hi: ti.i32, part: ti.types.ndarray()) -> ti.f64:
    """z ← r / diag where diag > 0 (else 0) on [lo, hi); return r·z. The blocks are the absolute ones
    (from lo // BLOCK), so a span that holds every nonzero sums exactly as the whole vector does."""
    b0 = lo // BLOCK
    nb = (hi + BLOCK - 1) // BLOCK - b0
    ti.loop_config(serialize=not par)
    for k in range(nb):
        blk = b0 + k
        acc = ti.cast(0.0, ti.f64)
        for c in range(ti.max(lo, blk * BLOCK), ti.min(hi, (blk + 1) * BLOCK)):
            zc = ti.cast(0.0, ti.f64)
            if diag[c] > 0.0:
                zc = r[c] / ti.cast(diag[c], ti.f64)
            z[c] = zc
            acc += r[c] * zc
        part[k] = acc
    return block_total(part, nb)


def jacobi(par: bool, r, diag, z, n: int, part, span=None) -> float:
    """The diagonal preconditioner as a `PCG.solve` callback body: z ← D⁻¹r, returns r·z; `span`
    (lo, hi): only there (z must be 0 outside it)."""
    lo, hi = span if span is not None else (0, n)
    return float(_jacobi(par, r, diag, z, lo, hi, part))


class PCG:
    """Preconditioned CG for an SPD operator given as callbacks.

    `apply(s, As) -> s·As` and `precond(r, r32, z) -> r·z` work on this object's arrays; the
    solution is left in `q`. `r32` is an f32 copy of the residual kept up to date for
    single-precision preconditioners (a multigrid V-cycle); pass your own array to have it written
    there (it needs n entries at least)."""

    def __init__(self, n: int, r32=None, parallel: bool = True):
        self.n, self.par = int(n), bool(parallel)
        self.q = ti.ndarray(ti.f64, self.n)    # the solution
        self.b = ti.ndarray(ti.f64, self.n)    # right-hand side (the caller fills it)
        self.r = ti.ndarray(ti.f64, self.n)    # residual b − A q
        self.z = ti.ndarray(ti.f64, self.n)    # preconditioned residual
        self.s = ti.ndarray(ti.f64, self.n)    # search direction
        self.As = ti.ndarray(ti.f64, self.n)   # A s
        self.part = ti.ndarray(ti.f64, self.n // BLOCK + 2)  # block sums of the dot products
        self.r32 = r32 if r32 is not None else ti.ndarray(ti.f32, self.n)
        self._span = (0, self.n)

    def solve(self, apply, precond, tol_abs: float, max_iters: int, x0=None, span=None, rows=None):
        """Solve A q = b from q = 0 (or from the guess `x0`, an array of n entries) to max|r| ≤ tol_abs;
        return (iterations, max|r|). `span` (lo, hi): the vector updates visit only [lo, hi), which must
        hold every unknown (b, x0, A's output and the preconditioner's are 0 outside it; q, r, s, z are
        zeroed when the span changes and stay 0 outside it): a pour's unknowns fill a few % of the grid.
        `rows` (array, count, nx): the updates visit only the cells of these x-rows, which hold every
        unknown (from q = 0, which is cleared everywhere; `apply` and `precond` must visit them alone too:
        r, s, z outside them are stale)."""
        par = self.par
        if rows is not None:  # x0 unused: the row mode starts from q = 0
            rw, nrow, nx = rows
            self.q.fill(0.0)
            rmax = float(_start_rows(self.b, self.q, self.r, self.r32, rw, nrow, nx))

            def step(alpha):
                return float(_step_rows(self.q, self.r, self.s, self.As, self.r32, alpha, rw, nrow, nx))

            def direction(beta):
                _direction_rows(self.s, self.z, beta, rw, nrow, nx)
        else:
            lo, hi = span if span is not None else (0, self.n)
            if span is not None and self._span != (lo, hi):
                for v in (self.q, self.r, self.s, self.z):
                    v.fill(0.0)
            self._span = (lo, hi)
            if x0 is None:
                rmax = float(_start(par, self.b, self.q, self.r, self.r32, lo, hi))
            else:
                apply(x0, self.As)
                rmax = float(_start_from(par, self.b, x0, self.As, self.q, self.r, self.r32, lo, hi))

            def step(alpha):
                return float(_step(par, self.q, self.r, self.s, self.As, self.r32, alpha, lo, hi))

            def direction(beta):
                _direction(par, self.s, self.z, beta, lo, hi)
        if rmax <= tol_abs:
            return 0, rmax
        rho = precond(self.r, self.r32, self.z)
        direction(0.0)
        it = 0
        for it in range(1, max_iters + 1):
            sAs = apply(self.s, self.As)
            if not (sAs > 0.0 and rho > 0.0) or not math.isfinite(sAs):
                break  # converged to round-off (or lost positivity): keep the best iterate
            rmax = step(rho / sAs)
            if rmax <= tol_abs:
                break
            rho_new = precond(self.r, self.r32, self.z)
            direction(rho_new / rho)
            rho = rho_new
        return it, rmax

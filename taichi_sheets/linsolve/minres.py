"""Preconditioned MINRES (Paige & Saunders 1975) on persistent arrays, for symmetric indefinite systems
such as the saddle point [[A, G], [Gᵀ, 0]] of a coupled Stokes step (SPEC §11).

CG needs a positive definite matrix; a saddle point has the Schur complement's negative eigenvalues
too. MINRES minimises the residual over the same Krylov space with a three-term (Lanczos)
recurrence, and takes any symmetric positive definite preconditioner M ≈ |K| (a block diagonal of
V-cycles, Elman, Silvester & Wathen 2014 §4). The recurrence follows scipy.sparse.linalg.minres.

Vectors are flat f64 ndarrays of n entries, allocated once; sums are blocked (serial within blocks
of BLOCK, then a serial pass over the block sums), so a solve is reproducible bit for bit.
"""
import math

import taichi as ti

from ..funcs import block_total
from .cg import BLOCK


# Each vector pass is two plain loops, one per span [a0, a1) and [b0, b1): an index mapped from one
# counter (a select per entry) ran the memory-bound passes ~1.7× slower. Sums are blocked per span.
@ti.kernel
def _residual0(b: ti.types.ndarray(), Ax: ti.types.ndarray(), r: ti.types.ndarray(), a0: ti.i32, a1: ti.i32,
               b0: ti.i32, b1: ti.i32):
    """r ← b − A x0."""
    for c in range(a0, a1):
        r[c] = b[c] - Ax[c]
    for c in range(b0, b1):
        r[c] = b[c] - Ax[c]


@ti.kernel
def _scaled(y: ti.types.ndarray(), v: ti.types.ndarray(), s: ti.f64, a0: ti.i32, a1: ti.i32, b0: ti.i32, b1: ti.i32):
    for c in range(a0, a1):
        v[c] = s * y[c]
    for c in range(b0, b1):
        v[c] = s * y[c]


@ti.func
def _block(blk, na, a0, a1, b0, b1):
    """Block blk's index range: the first na blocks tile [a0, a1), the rest [b0, b1)."""
    lo, hi = 0, 0
    if blk < na:
        lo = a0 + blk * BLOCK
        hi = ti.min(a1, lo + BLOCK)
    else:
        lo = b0 + (blk - na) * BLOCK
        hi = ti.min(b1, lo + BLOCK)
    return lo, hi


@ti.kernel
def _lanczos(y: ti.types.ndarray(), v: ti.types.ndarray(), r1: ti.types.ndarray(), r2: ti.types.ndarray(),
             c1: ti.f64, beta: ti.f64, a0: ti.i32, a1: ti.i32, b0: ti.i32, b1: ti.i32,
             part: ti.types.ndarray()) -> ti.f64:
    """y ← y − c1·r1 (the previous Lanczos vector's share), α = v·y, y ← y − (α/β)·r2; return α
    (one launch: a launch costs more than these loops on the CPU, see multigrid's _mg_tail)."""
    na = (a1 - a0 + BLOCK - 1) // BLOCK
    nb = na + (b1 - b0 + BLOCK - 1) // BLOCK
    for blk in range(nb):
        lo, hi = _block(blk, na, a0, a1, b0, b1)
        acc = ti.cast(0.0, ti.f64)
        for c in range(lo, hi):
            yc = y[c] - c1 * r1[c]
            y[c] = yc
            acc += v[c] * yc
        part[blk] = acc
    alfa = block_total(part, nb)
    c2 = alfa / beta
    for c in range(a0, a1):
        y[c] -= c2 * r2[c]
    for c in range(b0, b1):
        y[c] -= c2 * r2[c]
    return alfa


@ti.func
def _direction_at(v: ti.template(), w1: ti.template(), w2: ti.template(), w: ti.template(), x: ti.template(),
                  oldeps, delta, denom, phi, y: ti.template(), s, c):
    wc = (v[c] - oldeps * w1[c] - delta * w2[c]) * denom
    w[c] = wc
    x[c] += phi * wc
    v[c] = s * y[c]


@ti.kernel
def _directions(v: ti.types.ndarray(), w1: ti.types.ndarray(), w2: ti.types.ndarray(), w: ti.types.ndarray(),
                x: ti.types.ndarray(), oldeps: ti.f64, delta: ti.f64, denom: ti.f64, phi: ti.f64,
                y: ti.types.ndarray(), s: ti.f64, a0: ti.i32, a1: ti.i32, b0: ti.i32, b1: ti.i32):
    """w ← (v − ε·w1 − δ·w2)/γ (the QR factor's new direction), x += φ·w; then the next Lanczos
    vector v ← s·y (the next iteration's first step, in the same launch)."""
    for c in range(a0, a1):
        _direction_at(v, w1, w2, w, x, oldeps, delta, denom, phi, y, s, c)
    for c in range(b0, b1):
        _direction_at(v, w1, w2, w, x, oldeps, delta, denom, phi, y, s, c)


class MINRES:
    """Preconditioned MINRES for a symmetric operator given as callbacks.

    `apply(s, As)`: As ← A s; `precond(r, z) -> r·z`: z ← M⁻¹ r with M symmetric positive definite.
    The caller fills `b`; the solution is left in `x`."""

    def __init__(self, n: int):
        self.n = int(n)
        self.b, self.x = ti.ndarray(ti.f64, self.n), ti.ndarray(ti.f64, self.n)
        self._v = [ti.ndarray(ti.f64, self.n) for _ in range(7)]  # r1, r2, y, v, w, w1, w2
        self.part = ti.ndarray(ti.f64, self.n // BLOCK + 3)  # two spans' partial blocks

    def solve(self, apply, precond, rtol: float, max_iters: int, x0=None, atol: float = 0.0, spans=None):
        """Solve A x = b from x = 0 (or the guess `x0`); stop when the preconditioned residual norm
        √(rᵀM⁻¹r), which MINRES tracks for free (`norm` after the solve), falls below rtol × its
        start or below atol. Return (iterations, the estimate's ratio to its start).

        `spans` = ((a0, a1), (b0, b1)): every unknown's index lies in [a0, a1) or [b0, b1) (a0 ≤ a1 ≤ b0
        ≤ b1); the vector updates and sums visit only those (a honey rope's unknowns span ~2/3 of the
        grid's index range at the end of its pour). Then b and x0 must be 0 at the other indices, and
        `apply` and `precond` must read only the unknowns and write 0 there or nothing (the solve
        zeroes its work vectors)."""
        n = self.n
        self.history = []  # the estimate's ratio per iteration (diagnostics)
        r1, r2, y, v, w, w1, w2 = self._v
        (a0, a1), (b0, b1) = spans if spans is not None else ((0, n), (n, n))
        if not 0 <= a0 <= a1 <= b0 <= b1 <= n:
            raise ValueError(f"MINRES spans {spans} are not ordered inside [0, {n}]")
        sp = (a0, a1, b0, b1)
        if spans is not None:
            for vec in (r1, y, v, w1):  # r1 is then written on the spans only (from x0); r2 copies it
                vec.fill(0.0)
        if x0 is None:
            self.x.fill(0.0)
            r1.copy_from(self.b)
        else:
            self.x.copy_from(x0)
            apply(self.x, y)
            _residual0(self.b, y, r1, *sp)
        beta1 = precond(r1, y)
        if not beta1 > 0.0 or not math.isfinite(beta1):
            self.norm = 0.0 if beta1 == 0.0 else float("nan")
            return 0, self.norm
        beta1 = math.sqrt(beta1)
        if beta1 <= atol:
            self.norm = beta1
            return 0, 1.0
        r2.copy_from(r1)
        w.fill(0.0)
        w2.fill(0.0)
        oldb, beta, dbar, epsln, phibar, cs, sn = 0.0, beta1, 0.0, 0.0, beta1, -1.0, 0.0
        it = 0
        _scaled(y, v, 1.0 / beta, *sp)
        for it in range(1, max_iters + 1):
            apply(v, y)  # v = y/β: set before the loop, then by _directions
            alfa = float(_lanczos(y, v, r1, r2, beta / oldb if it >= 2 else 0.0, beta, *sp, self.part))
            r1, r2, y = r2, y, r1      # r1 ← r2, r2 ← y; y's storage is free
            bb = precond(r2, y)
            if not bb >= 0.0 or not math.isfinite(bb):
                self.norm = float("nan")  # an indefinite (or broken) preconditioner, or a NaN in A
                return it, self.norm
            oldb, beta = beta, math.sqrt(bb)
            oldeps = epsln
            delta = cs * dbar + sn * alfa
            gbar = sn * dbar - cs * alfa
            epsln = sn * beta
            dbar = -cs * beta
            gamma = max(math.hypot(gbar, beta), 1e-300)
            cs, sn = gbar / gamma, beta / gamma
            phi = cs * phibar
            phibar = sn * phibar
            w1, w2, w = w2, w, w1
            _directions(v, w1, w2, w, self.x, oldeps, delta, 1.0 / gamma, phi, y, 1.0 / beta if beta > 0.0 else 0.0,
                        *sp)
            ratio = phibar / beta1
            self.history.append(ratio)
            if ratio <= rtol or phibar <= atol:
                break
            if beta == 0.0:
                break  # the Krylov space is exhausted: x is exact
        self._v = [r1, r2, y, v, w, w1, w2]
        self.norm = phibar  # the last estimate of √(rᵀM⁻¹r)
        return it, phibar / beta1

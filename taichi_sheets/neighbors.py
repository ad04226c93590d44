"""The cell-sorted neighbour structure (SPEC §1.1): counting sort plus prefix sum.

After `sort`, particles are stored in cell order (x fastest, last axis slowest) and the particles of
flat cell c are [start[c], start[c+1]). Particles flagged DEAD (removed by the sheet stage) are
binned past the last cell and dropped, so the sort is also the compaction. Every neighbour query and every slab scatter uses it. Within
a cell the previous order is kept (a stable sort), so a run is reproducible bit for bit despite the
parallel atomic counting.
"""

import math

import taichi as ti

from .errors import SortError
from .funcs import ivec3, lin, unlin
from .particles import ATTRS, DEAD

SCAN_BLOCK = 1024


@ti.func
def _bin(dim: ti.template(), xp, inv_dx, res):
    """The cell a point is binned in (clamped into the grid: outside points go to the edge cells)."""
    I = ti.Vector([0] * dim)
    for a in ti.static(range(dim)):
        I[a] = ti.min(ti.max(ti.cast(ti.floor(xp[a] * inv_dx), ti.i32), 0), res[a] - 1)
    return I


@ti.kernel
def _count(dim: ti.template(), dead: ti.template(), x: ti.types.ndarray(), fl: ti.types.ndarray(), n: ti.i32,
           inv_dx: ti.f32, res: ivec3, count: ti.types.ndarray(), pcell: ti.types.ndarray(), rank: ti.types.ndarray(),
           nc: ti.i32):
    """Each point's cell and its rank among its cell's points; with `dead` (a flag bit, static) the
    points flagged so go to the bin past the last cell (dead = 0: `fl` is not read)."""
    for c in range(nc + 1):
        count[c] = 0
    for p in range(n):
        c = lin(dim, _bin(dim, x[p], inv_dx, res), res)
        if ti.static(dead != 0):
            if fl[p] & dead:
                c = nc
        pcell[p] = c
        rank[p] = ti.atomic_add(count[c], 1)


@ti.kernel
def _exclusive_scan(count: ti.types.ndarray(), start: ti.types.ndarray(), bsum: ti.types.ndarray(), nc: ti.i32):
    """Blocked scan: serial within blocks of 1024 in parallel, a serial pass over block sums, then a
    parallel add. (`ti.algorithms.PrefixSumExecutor` fails on the CPU backend, SPEC §9.)"""
    nb = (nc + SCAN_BLOCK - 1) // SCAN_BLOCK
    for b in range(nb):
        s = 0
        for c in range(b * SCAN_BLOCK, ti.min(nc, (b + 1) * SCAN_BLOCK)):
            start[c] = s
            s += count[c]
        bsum[b] = s
    ti.loop_config(serialize=True)
    for b in range(nb):
        if b == 0:
            start[nc] = 0
        t = bsum[b]
        bsum[b] = start[nc]
        start[nc] += t
    for c in range(nc):
        start[c] += bsum[c // SCAN_BLOCK]


@ti.func
def _stable_order(n, pcell: ti.template(), rank: ti.template(), start: ti.template(), src: ti.template(), nc):
    """src[k]: the index of the point that goes to slot k. Within a cell the points keep their old
    order (the atomic ranks do not), so a run reproduces bit for bit."""
    for p in range(n):
        src[start[pcell[p]] + rank[p]] = p
    for c in range(nc):  # insertion sort by old index: cells hold a handful of particles
        for i in range(start[c] + 1, start[c + 1]):
            key = src[i]
            j = i - 1
            while j >= start[c] and src[j] > key:
                src[j + 1] = src[j]
                j -= 1
            src[j + 1] = key


@ti.kernel
def _order(n: ti.i32, pcell: ti.types.ndarray(), rank: ti.types.ndarray(), start: ti.types.ndarray(),
           src: ti.types.ndarray(), nc: ti.i32):
    _stable_order(n, pcell, rank, start, src, nc)


@ti.kernel
def _place(affine: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray(),
           lvl: ti.types.ndarray(), fl: ti.types.ndarray(), st: ti.types.ndarray(), ax: ti.types.ndarray(),
           af: ti.types.ndarray(), x2: ti.types.ndarray(), v2: ti.types.ndarray(), m2: ti.types.ndarray(),
           lvl2: ti.types.ndarray(), fl2: ti.types.ndarray(), st2: ti.types.ndarray(), ax2: ti.types.ndarray(),
           af2: ti.types.ndarray(),
           n: ti.i32, pcell: ti.types.ndarray(), rank: ti.types.ndarray(), start: ti.types.ndarray(),
           src: ti.types.ndarray(), bcell: ti.types.ndarray(), nc: ti.i32):
    _stable_order(n, pcell, rank, start, src, nc)
    for d in range(start[nc]):  # the dead, binned past the last cell, are left behind
        s = src[d]
        bcell[d] = pcell[s]
        x2[d] = x[s]
        v2[d] = v[s]
        m2[d] = m[s]
        lvl2[d] = lvl[s]
        fl2[d] = fl[s]
        st2[d] = st[s]
        ax2[d] = ax[s]
        if ti.static(affine):  # APIC's C_p, only where a run carries it (`transfer=apic`)
            af2[d] = af[s]


@ti.kernel
def _drift(dim: ti.template(), x: ti.types.ndarray(), lvl: ti.types.ndarray(), bcell: ti.types.ndarray(),
           n_sorted: ti.i32, n: ti.i32, inv_dx: ti.f32, res: ivec3) -> ti.types.vector(2, ti.i32):
    """(the most cells any of the first n_sorted particles lies from the cell it was binned in, along
    any axis; the largest level of all n)."""
    far, top = 0, 0
    for i in range(n):
        if i < n_sorted:
            d = ti.abs(_bin(dim, x[i], inv_dx, res) - unlin(dim, bcell[i], res)).max()
            ti.atomic_max(far, d)
        ti.atomic_max(top, lvl[i])
    return ti.Vector([far, top])


@ti.kernel
def _cell_mass(m: ti.types.ndarray(), start: ti.types.ndarray(), nc: ti.i32, out: ti.types.ndarray()):
    for c in range(nc):
        s = 0.0
        for i in range(start[c], start[c + 1]):
            s += m[i]
        out[c] = s


class CellSort:
    """The one neighbour structure (SPEC §1.1) and its invariant (SPEC §14): after `sort` the first
    `n_sorted` particles are in cell order, each in the cell `start` gives it. Stages that move
    binned particles declare how far (`moved_by`; `stale` when unbounded, as advection); appended
    particles lie past `n_sorted`. Gathers, which read neighbours by their bins, `require_fresh`
    (nothing moved or appended); P2G's slabs allow a cell of drift and `check` measures it, with the
    largest level its stencil must cover."""

    def __init__(self, dim: int, res: tuple, dx: float):
        self.dim, self.dx = dim, dx
        self.res = tuple(res) + (1,) * (3 - len(res))
        self.nc = 1
        for r in res:
            self.nc *= r
        self.count = ti.ndarray(ti.i32, self.nc + 1)   # particles per cell; [nc] counts the dead
        self.start = ti.ndarray(ti.i32, self.nc + 2)   # first particle of each cell; [nc] = alive
        self.bsum = ti.ndarray(ti.i32, self.nc // SCAN_BLOCK + 2)
        self.cap = 0
        self.owner = None      # the particles of the last sort (id), n_sorted of them binned
        self.n_sorted = 0
        self.moved = math.inf  # declared bound on how far a binned particle moved since the sort (m)
        self.movers = []       # the stages that declared it

    def _ensure(self, cap):
        if cap > self.cap:
            self.cap = cap
            self.pcell = ti.ndarray(ti.i32, cap)
            self.rank = ti.ndarray(ti.i32, cap)
            self.src = ti.ndarray(ti.i32, cap)
            self.bcell = ti.ndarray(ti.i32, cap)  # the cell each sorted particle was binned in

    def cell_mass(self, p, out) -> None:
        """out[c] = Σ m over the particles binned in cell c (full-particle units): with adaptive
        sampling a merged particle counts its level, where the particle count would count it once."""
        _cell_mass(p.m, self.start, self.nc, out)

    def sort(self, p, dead: int = 0) -> None:
        """Reorder particles `p` into cell order, rebuild `start`, and drop the `dead` particles
        flagged DEAD (their number is known to the caller, so no read-back is needed)."""
        self._ensure(p.capacity)
        _count(self.dim, DEAD, p.x, p.flags, p.n, 1.0 / self.dx, self.res, self.count, self.pcell, self.rank, self.nc)
        _exclusive_scan(self.count, self.start, self.bsum, self.nc + 1)
        _place(p.affine, *(p.front[a] for a in ATTRS), *(p.back[a] for a in ATTRS), p.n, self.pcell, self.rank,
               self.start, self.src, self.bcell, self.nc)
        p.swap()
        p.n -= dead
        self.owner, self.n_sorted, self.moved, self.movers = id(p), p.n, 0.0, []

    # -- the invariant (SPEC §14) ------------------------------------------------------------------
    def moved_by(self, distance: float, stage: str) -> None:
        """`stage` moved binned particles by at most `distance` (m) since the sort."""
        self.moved += distance
        self.movers.append(stage)

    def stale(self, stage: str) -> None:
        """`stage` moved particles by any amount: nothing may read the bins until the next sort."""
        self.moved_by(math.inf, stage)

    def reach(self) -> int:
        """Cells a binned particle may lie from its bin, as declared."""
        return math.ceil(self.moved / self.dx - 1e-6) if math.isfinite(self.moved) else 1 << 30

    def _where(self) -> str:
        return f" (moved by: {', '.join(self.movers)})" if self.movers else ""

    def require_fresh(self, p, stage: str) -> None:
        """A gather over the bins: every particle binned where it is, none appended since."""
        if self.owner != id(p) or p.n != self.n_sorted or self.moved > 0.0:
            raise SortError(f"{stage} gathers over the cell sort, but since it the particles "
                            f"{'were not sorted' if self.owner != id(p) else 'changed'}: {p.n} now, "
                            f"{self.n_sorted} binned, moved up to {self.moved:.3g} m{self._where()}. "
                            "Hint: sort first (CellSort.sort)")

    def check(self, p, reach: int, level_max: int, stage: str) -> None:
        """Measure what `stage` relies on: the first n_sorted particles within `reach` cells of
        their bins (the declared drift must not exceed it either) and no level above `level_max`
        (the stencil it was built for). One pass over the particles."""
        if self.owner != id(p) or p.n < self.n_sorted:
            raise SortError(f"{stage} reads the cell sort of other particles (or fewer: {p.n} < "
                            f"{self.n_sorted}). Hint: sort first")
        if self.reach() > reach:
            raise SortError(f"{stage} allows particles {reach} cell(s) from their bins, but they were declared "
                            f"to move up to {self.moved:.3g} m = {self.reach()} cells{self._where()}. "
                            "Hint: sort again before it")
        if p.n == 0:
            return
        far, top = (int(v) for v in _drift(self.dim, p.x, p.level, self.bcell, self.n_sorted, p.n, 1.0 / self.dx,
                                           self.res))
        if far > reach:
            raise SortError(f"{stage}: a particle lies {far} cells from the cell it was sorted into (allowed: "
                            f"{reach}; declared: {self.moved:.3g} m{self._where()}): a stage moved particles "
                            "further than it declared")
        if top > level_max:
            raise SortError(f"{stage}: a particle of level {top} but the stencil covers level {level_max} "
                            "(its support would be cut)")

    def order(self, x, n: int):
        """Bin n points x (no flags) as `sort` does, without moving them: returns `src`, the points'
        indices in cell order (the caller moves its own arrays), and `start` is theirs."""
        self._ensure(n)
        _count(self.dim, 0, x, self.pcell, n, 1.0 / self.dx, self.res, self.count, self.pcell, self.rank, self.nc)
        _exclusive_scan(self.count, self.start, self.bsum, self.nc + 1)
        _order(n, self.pcell, self.rank, self.start, self.src, self.nc)
        self.owner, self.n_sorted, self.moved, self.movers = id(x), n, 0.0, []
        return self.src

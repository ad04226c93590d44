"""The cell-sorted neighbour structure (SPEC §1.1): counting sort plus prefix sum.

After `sort`, particles are stored in cell order (x fastest, last axis slowest) and the particles of
flat cell c are [start[c], start[c+1]). Particles flagged DEAD (removed by the sheet stage) are
binned past the last cell and dropped, so the sort is also the compaction. Every neighbour query and every slab scatter uses it. Within
a cell the previous order is kept (a stable sort), so a run is reproducible bit for bit despite the
parallel atomic counting.
"""

import taichi as ti

from .funcs import ivec3, lin
from .particles import ATTRS, DEAD

SCAN_BLOCK = 1024


@ti.kernel
def _count(dim: ti.template(), x: ti.types.ndarray(), fl: ti.types.ndarray(), dead: ti.i32, n: ti.i32,
           inv_dx: ti.f32, res: ivec3, count: ti.types.ndarray(), pcell: ti.types.ndarray(), rank: ti.types.ndarray(), nc: ti.i32):
    for c in range(nc + 1):
        count[c] = 0
    for p in range(n):
        I = ti.Vector([0] * dim)
        for a in ti.static(range(dim)):
            I[a] = ti.min(ti.max(ti.cast(ti.floor(x[p][a] * inv_dx), ti.i32), 0), res[a] - 1)
        c = lin(dim, I, res)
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


@ti.kernel
def _place(affine: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray(),
           lvl: ti.types.ndarray(), fl: ti.types.ndarray(), st: ti.types.ndarray(), ax: ti.types.ndarray(),
           af: ti.types.ndarray(), x2: ti.types.ndarray(), v2: ti.types.ndarray(), m2: ti.types.ndarray(),
           lvl2: ti.types.ndarray(), fl2: ti.types.ndarray(), st2: ti.types.ndarray(), ax2: ti.types.ndarray(),
           af2: ti.types.ndarray(),
           n: ti.i32, pcell: ti.types.ndarray(), rank: ti.types.ndarray(), start: ti.types.ndarray(),
           src: ti.types.ndarray(), nc: ti.i32):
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
    for d in range(start[nc]):  # the dead, binned past the last cell, are left behind
        s = src[d]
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
def _cell_mass(m: ti.types.ndarray(), start: ti.types.ndarray(), nc: ti.i32, out: ti.types.ndarray()):
    for c in range(nc):
        s = 0.0
        for i in range(start[c], start[c + 1]):
            s += m[i]
        out[c] = s


class CellSort:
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

    def _ensure(self, cap):
        if cap > self.cap:
            self.cap = cap
            self.pcell = ti.ndarray(ti.i32, cap)
            self.rank = ti.ndarray(ti.i32, cap)
            self.src = ti.ndarray(ti.i32, cap)

    def cell_mass(self, p, out) -> None:
        """out[c] = Σ m over the particles binned in cell c (full-particle units): with adaptive
        sampling a merged particle counts its level, where the particle count would count it once."""
        _cell_mass(p.m, self.start, self.nc, out)

    def sort(self, p, dead: int = 0, drop: bool = True) -> None:
        """Reorder particles `p` into cell order, rebuild `start`, and drop the `dead` particles
        flagged DEAD (their number is known to the caller, so no read-back is needed). With
        drop=False the flags are not read (the thin-sheet candidates store an index there)."""
        self._ensure(p.capacity)
        _count(self.dim, p.x, p.flags, DEAD if drop else 0, p.n, 1.0 / self.dx, self.res, self.count, self.pcell, self.rank, self.nc)
        _exclusive_scan(self.count, self.start, self.bsum, self.nc + 1)
        _place(p.affine, *(p.front[a] for a in ATTRS), *(p.back[a] for a in ATTRS), p.n, self.pcell, self.rank,
               self.start, self.src, self.nc)
        p.swap()
        p.n -= dead

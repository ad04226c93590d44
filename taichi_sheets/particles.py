"""Particles: structure-of-arrays with a capacity and a count.

Arrays are Taichi ndarrays rather than fields: kernels then compile once per dimension and are
reused by every Simulation, resolution and test (a field passed as a template compiles a new
kernel per field, SPEC §9), and the sort can swap its two buffers without copying.
"""

import numpy as np
import taichi as ti

from .funcs import block_total

# flags bits
EMITTED = 1       # came from a nozzle
INSERTED = 2      # inserted by sheet preservation (Ando Alg. 1); only these may be removed (Eq. 24)
THIN = 4          # the local distribution is flat (Eq. 20), set each substep by the sheet stage
SURFACE = 8       # ρ ≤ α_∂Ω (Eq. 12) and anisotropy computed, set each substep
DEAD = 16         # removed this substep (mass 0); the next sort drops it
TRANSIENT = THIN | SURFACE
# bits 8-11: which of the scene's viscosities the particle carries (Scene.viscosities; 0 = the
# material's), so two liquids of different viscosity can share a scene (SPEC §11)
LIQUID_SHIFT = 8
LIQUID_MASK = 15 << LIQUID_SHIFT

ATTRS = ("x", "v", "m", "level", "flags", "stretch", "axes", "c")


@ti.kernel
def _copy_in(x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
             fl: ti.types.ndarray(), st: ti.types.ndarray(), ax: ti.types.ndarray(), af: ti.types.ndarray(),
             sx: ti.types.ndarray(), sv: ti.types.ndarray(), sm: ti.types.ndarray(), sl: ti.types.ndarray(),
             sf: ti.types.ndarray(), sst: ti.types.ndarray(), sax: ti.types.ndarray(), saf: ti.types.ndarray(),
             offset: ti.i32, k: ti.i32):
    for i in range(k):
        x[offset + i] = sx[i]
        v[offset + i] = sv[i]
        m[offset + i] = sm[i]
        lvl[offset + i] = sl[i]
        fl[offset + i] = sf[i]
        st[offset + i] = sst[i]
        ax[offset + i] = sax[i]
        af[offset + i] = saf[i]


@ti.kernel
def _speed_stats(v: ti.types.ndarray(), n: ti.i32) -> ti.types.vector(2, ti.f32):
    """(max |v|, the number of non-finite velocities) (NaN fails every comparison); returned, not
    read back from an array (a read-back is one more launch)."""
    vmax = 0.0
    bad = 0.0
    for p in range(n):
        s = v[p].norm()
        if not (s < 1e30):
            bad += 1.0
        else:
            ti.atomic_max(vmax, s)
    return ti.Vector([vmax, bad])


@ti.kernel
def _mass_sum(m: ti.types.ndarray(), n: ti.i32, part: ti.types.ndarray()) -> ti.f64:
    """Deterministic (blocked, then serial) sum, so runs with one seed reproduce bit for bit."""
    nb = (n + 1023) // 1024
    for b in range(nb):
        s = ti.cast(0.0, ti.f64)
        for i in range(b * 1024, ti.min(n, b * 1024 + 1024)):
            s += ti.cast(m[i], ti.f64)
        part[b] = s
    return block_total(part, nb)


class Particles:
    """Position x (m), velocity v (m/s), mass m (in full-particle units: 1 for a lattice particle),
    level ℓ (base particles it stands for, SPEC §1), flags (bits above), and the anisotropy of the
    local distribution (Ando Eq. 17–19): stretch = eigenvalues σ1 ≥ … ≥ σd of the covariance (m²)
    and axes = its eigenvectors as columns (identity and the isotropic lattice value off the surface).
    The surface mesher and the position correction read them. c: the affine velocity ∂u/∂x (1/s) of
    `SolverParams.transfer = apic` (zero, and unused, with flip)."""

    def __init__(self, dim: int, capacity: int = 1024):
        self.dim = dim
        self.n = 0
        self.capacity = 0
        self.level_max = 1  # largest level ever added (kernels for unit particles only where it is 1)
        self.affine = False  # C_p in use (`transfer=apic`): the sort moves it and checkpoints keep it
        self._alloc(max(16, capacity))

    def _make(self, cap):
        d = self.dim
        return dict(x=ti.Vector.ndarray(d, ti.f32, cap), v=ti.Vector.ndarray(d, ti.f32, cap),
                    m=ti.ndarray(ti.f32, cap), level=ti.ndarray(ti.i32, cap), flags=ti.ndarray(ti.i32, cap),
                    stretch=ti.Vector.ndarray(d, ti.f32, cap), axes=ti.Matrix.ndarray(d, d, ti.f32, cap),
                    c=ti.Matrix.ndarray(d, d, ti.f32, cap))

    def _alloc(self, cap):
        keep = self.numpy() if self.n else None
        self.capacity = cap
        self.front, self.back = self._make(cap), self._make(cap)
        self._part = ti.ndarray(ti.f64, cap // 1024 + 2)
        if keep is not None:
            n, self.n = self.n, 0
            self.add(**keep)
            assert self.n == n

    def __getattr__(self, name):
        if name in ATTRS:
            return self.__dict__["front"][name]
        raise AttributeError(name)

    def swap(self):
        """After a gather into `back`, make it current (the sort's double buffer)."""
        self.front, self.back = self.back, self.front

    def add(self, x, v, m=None, level=None, flags=None, stretch=None, axes=None, c=None):
        x = np.asarray(x, np.float32).reshape(-1, self.dim)
        k = len(x)
        if k == 0:
            return
        v = np.broadcast_to(np.asarray(v, np.float32), (k, self.dim))
        m = np.ones(k, np.float32) if m is None else np.broadcast_to(np.asarray(m, np.float32), (k,))
        level = np.ones(k, np.int32) if level is None else np.broadcast_to(np.asarray(level, np.int32), (k,))
        flags = np.zeros(k, np.int32) if flags is None else np.broadcast_to(np.asarray(flags, np.int32), (k,))
        stretch = np.ones((k, self.dim), np.float32) if stretch is None else \
            np.broadcast_to(np.asarray(stretch, np.float32), (k, self.dim))
        axes = np.broadcast_to(np.eye(self.dim, dtype=np.float32), (k, self.dim, self.dim)) if axes is None else \
            np.broadcast_to(np.asarray(axes, np.float32), (k, self.dim, self.dim))
        c = np.zeros((k, self.dim, self.dim), np.float32) if c is None else \
            np.broadcast_to(np.asarray(c, np.float32), (k, self.dim, self.dim))
        self.level_max = max(self.level_max, int(level.max()))
        self.reserve(self.n + k)
        st = self._make(k)
        for name, arr in zip(ATTRS, (x, v, m, level, flags, stretch, axes, c)):
            st[name].from_numpy(np.ascontiguousarray(arr))
        f = self.front
        _copy_in(*(f[a] for a in ATTRS), *(st[a] for a in ATTRS), self.n, k)
        self.n += k

    def reserve(self, n: int) -> None:
        """Make room for n particles (grows by half again, so repeated growth stays rare)."""
        if n > self.capacity:
            self._alloc(int(max(n, 1.5 * self.capacity)))

    def numpy(self) -> dict[str, np.ndarray]:
        return {name: self.front[name].to_numpy()[: self.n] for name in ATTRS if name != "c" or self.affine}

    def load(self, d: dict[str, np.ndarray]):
        self.n = 0
        self.level_max = 1
        if len(d["x"]) > self.capacity:
            self.capacity = 0
            self._alloc(len(d["x"]))
        self.add(d["x"], d["v"], d["m"], d["level"], d["flags"], d.get("stretch"), d.get("axes"),
                 d.get("c"))

    def speed_stats(self) -> tuple[float, int]:
        if self.n == 0:
            return 0.0, 0
        s = _speed_stats(self.v, self.n)
        return float(s[0]), int(s[1])

    def total_mass(self) -> float:
        return float(_mass_sum(self.m, self.n, self._part)) if self.n else 0.0

"""Liquid surfaces from particles (SPEC §5): anisotropic kernels after Yu & Turk (2013), a scalar
field on a grid finer than the simulation's, marching cubes (scikit-image) and mesh export (trimesh).

Each particle i contributes w(|G_i (x − x̃_i)|), w(q) = (1 − q²)³ for q < 1, around its smoothed
centre x̃_i = x_i + λ(x̄_i − x_i) (λ = 0.9). G_i comes from the covariance of Eq. 17–19 (shared with
the sheet stage): principal radii a_k ∝ max(√σ_k, √σ_1/k_r) (standard deviations, clamped relative to
the largest, so a flat sheet keeps a wide, thin kernel and no holes), scaled to keep the kernel's volume
that of the isotropic one (a_1·a_2·a_3 = r_iso³). Particles with too few neighbours (ρ below the
Yu & Turk N_ε = 25 of a full neighbourhood) get a small isotropic kernel k_n·r_iso. Every radius
is in units of the particle spacing d0, so the constants do not depend on the scene's size.
The iso-level is calibrated once per parameter set by running this same pipeline on a flat pool
of lattice particles: the level at which the pool's surface sits half a spacing above its last
layer of particles, so that a mesh's volume is the liquid's volume (the smoothing of centres and
the flattened kernels at the surface included).
"""
import dataclasses
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .config import Validated, param
from .errors import ConfigError
from .funcs import ivec3, row_span, rows_begin


@dataclass(frozen=True)
class SurfaceParams(Validated):
    """Surface reconstruction (SPEC §5, Yu & Turk 2013); radii in particle spacings d0."""
    prefix = "surface."
    anisotropic: bool = param(True, choices=(True, False), doc="anisotropic kernels (false: spheres)")
    refine: int = param(2, 1, 4, doc="field grid nodes per simulation cell along each axis (≥ 2 per SPEC)")
    radius: float = param(3.0, 1.0, 6.0, unit="d0", doc="isotropic kernel radius r_iso")
    smoothing: float = param(0.9, 0.0, 1.0, doc="λ: Laplacian smoothing of the kernel centres")
    smoothing_radius: float = param(2.0, 1.0, 4.0, unit="d0", doc="support of the centre smoothing")
    kr: float = param(4.0, 1.0, 16.0, doc="k_r: largest ratio of principal radii")
    kn: float = param(0.5, 0.1, 1.0, doc="k_n: radius factor for particles with few neighbours")
    n_eps: int = param(25, 1, 200, doc="N_ε: fewer neighbours than this gives the isotropic k_n kernel")
    mesh_smoothing: int = param(30, 0, 200, doc="Taubin λ|μ smoothing passes on the mesh (0: none)")


@ti.func
def _w(q2):
    w = 0.0
    if q2 < 1.0:
        t = 1.0 - q2
        w = t * t * t
    return w


@ti.kernel
def _smooth(x: ti.types.ndarray(), n: ti.i32, start: ti.types.ndarray(), res: ivec3, dx: ti.f32, r: ti.f32,
            lam: ti.f32, centre: ti.types.ndarray()):
    """Yu & Turk's Laplacian smoothing of the centres: x̃_i = (1 − λ)x_i + λ·Σ w_ij x_j / Σ w_ij,
    w = 1 − (r_ij / r)³."""
    for i in range(n):
        xi = x[i]
        sw = 0.0
        sx = ti.Vector([0.0, 0.0, 0.0])
        lo, hi = rows_begin(3, xi, r, dx, res)
        for ra in range(lo[0], hi[0] + 1):
            for rb in range(lo[1], hi[1] + 1):
                p0, p1 = row_span(3, ra, rb, xi, r, dx, res, start)
                for j in range(p0, p1):
                    d = x[j] - xi
                    q = d.norm() / r
                    if q < 1.0:
                        w = 1.0 - q * q * q
                        sw += w
                        sx += w * d
        centre[i] = xi + lam * sx / ti.max(sw, 1e-20)


@ti.kernel
def _kernels(rho: ti.types.ndarray(), stretch: ti.types.ndarray(), axes: ti.types.ndarray(), n: ti.i32,
             r_iso: ti.f32, kr: ti.f32, kn: ti.f32, rho_few: ti.f32, aniso: ti.i32, G: ti.types.ndarray(),
             reach: ti.types.ndarray()):
    """Per particle: the matrix G_i mapping offsets to the unit ball, and the largest radius (the
    box it touches)."""
    for i in range(n):
        a = ti.Vector([r_iso, r_iso, r_iso])
        R = ti.Matrix.identity(ti.f32, 3)
        if rho[i] < rho_few:
            a = ti.Vector([kn * r_iso, kn * r_iso, kn * r_iso])
        elif aniso != 0:
            st = stretch[i]
            # radii ∝ standard deviations (√σ), clamped at 1/k_r of the largest
            s = ti.Vector([1.0, ti.max(ti.sqrt(st[1]), 1.0 / kr), ti.max(ti.sqrt(st[2]), 1.0 / kr)])
            g = ti.pow(s[0] * s[1] * s[2], 1.0 / 3.0)
            a = r_iso * s / g
            R = axes[i]
        Ginv = ti.Matrix.zero(ti.f32, 3, 3)
        for k in ti.static(range(3)):
            col = ti.Vector([R[0, k], R[1, k], R[2, k]])
            Ginv += (1.0 / a[k]) * col.outer_product(col)
        G[i] = Ginv
        reach[i] = ti.max(a[0], ti.max(a[1], a[2]))


@ti.kernel
def _splat(centre: ti.types.ndarray(), G: ti.types.ndarray(), reach: ti.types.ndarray(), n: ti.i32,
           origin: ti.types.vector(3, ti.f32), h: ti.f32, nres: ivec3, field: ti.types.ndarray()):
    """Scatter each kernel onto the field's nodes (node I at origin + I·h)."""
    for I in ti.grouped(field):
        field[I] = 0.0
    for i in range(n):
        c = centre[i]
        r = reach[i]
        lo = ti.Vector([0, 0, 0])
        hi = ti.Vector([0, 0, 0])
        for a in ti.static(range(3)):
            lo[a] = ti.max(ti.cast(ti.ceil((c[a] - r - origin[a]) / h), ti.i32), 0)
            hi[a] = ti.min(ti.cast(ti.floor((c[a] + r - origin[a]) / h), ti.i32), nres[a] - 1)
        for I in ti.grouped(ti.ndrange((lo[0], hi[0] + 1), (lo[1], hi[1] + 1), (lo[2], hi[2] + 1))):
            p = origin + I * h
            q = G[i] @ (p - c)
            w = _w(q.norm_sqr())
            if w > 0.0:
                ti.atomic_add(field[I], w)


def _lattice_full(r_iso: float, d0: float) -> float:
    """The field inside a full lattice of isotropic kernels (the normaliser: interior reads 1)."""
    k = int(np.ceil(r_iso / d0)) + 2
    ax = (np.arange(-k, k + 1)) * d0
    pts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)

    def field(at):
        q2 = np.sum((pts - at) ** 2, 1) / r_iso ** 2
        return float(np.sum(np.where(q2 < 1, (1 - q2) ** 3, 0.0)))
    return float(np.mean([field(np.array(o)) for o in ([0, 0, 0], [0.5 * d0] * 3)]))


class Surface:
    """Builds the field for one particle frame and meshes it. 3D only."""

    def __init__(self, dx: float, size, params: SurfaceParams = SurfaceParams(), calibrate: bool = True):
        self.prm, self.dx = params, float(dx)
        self.d0 = 0.5 * self.dx
        self.size = np.asarray(size, float)
        if self.size.size != 3:
            raise ConfigError("surface meshes are 3D only (2D runs write particles and images)")
        self.h = self.dx / params.refine
        self.r_iso = params.radius * self.d0
        self.full = _lattice_full(self.r_iso, self.d0)
        self.level = calibrated_level(params) if calibrate else 0.5
        pad = int(np.ceil(self.r_iso / self.h)) + 1  # room for the kernels beyond the walls, and a closed mesh
        self.origin = -pad * self.h * np.ones(3)
        self.nres = tuple(int(np.ceil(s / self.h)) + 1 + 2 * pad for s in self.size)
        self.field = ti.ndarray(ti.f32, self.nres)
        self.cap = 0

    def _ensure(self, n):
        if n > self.cap:
            self.cap = max(n, 1024)
            self.centre = ti.Vector.ndarray(3, ti.f32, self.cap)
            self.G = ti.Matrix.ndarray(3, 3, ti.f32, self.cap)
            self.reach = ti.ndarray(ti.f32, self.cap)

    def compute(self, n, x, rho, stretch, axes, cells) -> np.ndarray:
        """The field (normalised: 1 inside a full lattice) on the nodes, from the per-particle
        arrays of the sheet stage (Taichi ndarrays, sorted by `cells`) for the first n particles."""
        self._ensure(n)
        prm = self.prm
        # Yu & Turk's N_ε neighbours as a fraction of a full neighbourhood of the 2Δx kernel
        rho_few = prm.n_eps / (4.0 / 3.0 * np.pi * 4.0 ** 3)
        _smooth(x, n, cells.start, ti.Vector(list(cells.res)), self.dx, prm.smoothing_radius * self.d0,
                prm.smoothing, self.centre)
        _kernels(rho, stretch, axes, n, self.r_iso, prm.kr, prm.kn, rho_few, int(prm.anisotropic), self.G,
                 self.reach)
        _splat(self.centre, self.G, self.reach, n, ti.Vector(self.origin.astype(np.float32).tolist()), self.h,
               ti.Vector(list(self.nres)), self.field)
        return self.field.to_numpy() / self.full

    def mesh(self, f: np.ndarray):
        """Marching cubes at the calibrated iso-level: a closed (watertight) mesh wound outward
        (positive signed volume); None if empty. The field is larger inside, so the faces' normals
        point down its gradient ("ascent" winds them that way in scikit-image's convention). Nodes
        lying exactly on the level (a flat pool of lattice particles puts a whole layer there) give
        zero-area triangles whose edges are shared by 4-6 faces: not a manifold, so other tools
        see holes; they are dropped (allow_degenerate=False) before the vertices are merged."""
        import trimesh
        from skimage.measure import marching_cubes
        level = self.level
        if not (f.max() > level):
            return None
        v, faces, _, _ = marching_cubes(f, level=level, spacing=(self.h,) * 3, gradient_direction="ascent",
                                        allow_degenerate=False)
        m = trimesh.Trimesh(v + self.origin, faces, process=True)
        if m.is_winding_consistent and m.volume < 0:
            m.invert()
        if self.prm.mesh_smoothing:
            # Taubin's λ|μ filter (1995): a shrinking Laplacian step then an expanding one, a low-pass on
            # the surface that takes out the particle-scale bumps of a calm pool without the shrinkage of
            # plain Laplacian smoothing, so drops keep their volume and thin sheets their thickness; the
            # connectivity is untouched (still closed, still wound outward)
            trimesh.smoothing.filter_taubin(m, lamb=0.5, nu=0.52, iterations=self.prm.mesh_smoothing)
        return m


def particle_fields(p, aniso, cells) -> tuple:
    """Refresh the anisotropy of the current particles (sort + Eq. 12, 17–19) and return the arrays
    the surface needs."""
    cells.sort(p)
    aniso.analyse(p, cells)
    return p.n, p.x, aniso.rho, p.stretch, p.axes, cells


class Reconstructor:
    """Everything one domain's surface needs (grid, particle buffers, sort, sheet analysis, field),
    allocated once and reused frame after frame: allocating Taichi arrays per frame grew a long
    run's memory by gigabytes and slowed it down."""

    def __init__(self, dx: float, size, params: SurfaceParams = SurfaceParams(), calibrate: bool = True):
        from .config import SheetParams
        from .grid import Grid
        from .neighbors import CellSort
        from .particles import Particles
        from .anisotropy import Anisotropy
        self.size = np.asarray(size, float)
        res = tuple(int(round(s / dx)) for s in self.size)
        self.grid = Grid(3, res, dx)
        self.p = Particles(3, 1024)
        self.cells = CellSort(3, res, dx)
        self.aniso = Anisotropy(3, self.grid, SheetParams())
        self.surf = Surface(dx, self.size, params, calibrate)

    def __call__(self, x_np: np.ndarray, mesh: bool = True):
        """(surface, field, mesh or None) of one particle frame (NumPy positions)."""
        p = self.p
        p.n = 0
        p.reserve(len(x_np))
        p.add(x_np, np.zeros_like(x_np))
        surf = self.surf
        f = surf.compute(*particle_fields(p, self.aniso, self.cells)) if p.n else np.zeros(surf.nres, np.float32)
        return surf, f, (surf.mesh(f) if mesh else None)


def reconstruct(x_np: np.ndarray, dx: float, size, params: SurfaceParams = SurfaceParams(), calibrate=True,
                mesh=True):
    """(surface, field, mesh or None) of one particle frame given as NumPy positions (a cache on
    disk); mesh=False skips the marching cubes. For many frames keep a `Reconstructor`."""
    return Reconstructor(dx, size, params, calibrate)(x_np, mesh)


_LEVELS: dict = {}


def calibrated_level(params: SurfaceParams) -> float:
    """Iso-level (of the normalised field) at which a flat pool's surface lies half a particle
    spacing above its top layer; computed once per parameter set (scale-free: d0 units)."""
    key = dataclasses.astuple(params)
    if key not in _LEVELS:
        dx, n = 1.0, 16
        d0 = 0.5 * dx
        ax = (np.arange(2 * n) + 0.5) * d0
        ay = (np.arange(n) + 0.5) * d0       # pool depth n·d0 = half the box
        g = np.stack(np.meshgrid(ax, ay, ax, indexing="ij"), -1).reshape(-1, 3)
        surf, f, _ = reconstruct(g, dx, (n * dx,) * 3, params, calibrate=False)
        i0 = int(round((0.5 * n * dx - surf.origin[0]) / surf.h))
        column = f[i0, :, i0]
        ys = surf.origin[1] + np.arange(len(column)) * surf.h
        _LEVELS[key] = float(np.interp(n * d0, ys, column))
    return _LEVELS[key]

"""Signed-distance shapes (negative inside), evaluated with NumPy at set-up time.

Liquids are seeded and static solids rasterised onto the grid once, so the Taichi kernels only ever
sample one node-based solid distance field; the shapes themselves need no kernels. Every shape is
dimension-generic: its vectors have 2 or 3 components, matching the scene.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError


def _vec(v, name) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size not in (2, 3) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} = {tuple(v)} must have 2 or 3 finite components")
    return a


class Shape:
    dim: int

    def sdf(self, p: np.ndarray) -> np.ndarray:  # (N, dim) -> (N,)
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def describe(self) -> dict:
        d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()
             if not k.startswith("_")}
        return {"type": type(self).__name__, **d}


@dataclass
class Box(Shape):
    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self):
        self.lo, self.hi = _vec(self.lo, "Box.lo"), _vec(self.hi, "Box.hi")
        if self.lo.size != self.hi.size or np.any(self.hi <= self.lo):
            raise ConfigError(f"Box: hi {self.hi.tolist()} must exceed lo {self.lo.tolist()} on every axis")
        self.dim = self.lo.size

    def sdf(self, p):
        c, h = 0.5 * (self.lo + self.hi), 0.5 * (self.hi - self.lo)
        q = np.abs(p - c) - h
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def bounds(self):
        return self.lo, self.hi


@dataclass
class Sphere(Shape):
    center: np.ndarray
    radius: float

    def __post_init__(self):
        self.center = _vec(self.center, "Sphere.center")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ConfigError(f"Sphere.radius = {self.radius} is out of range: valid range (0, inf) m")
        self.dim = self.center.size

    def sdf(self, p):
        return np.linalg.norm(p - self.center, axis=1) - self.radius

    def bounds(self):
        return self.center - self.radius, self.center + self.radius


@dataclass
class Plane(Shape):
    """Half-space below a plane: inside where (p − point)·normal < 0 (a pool is Plane((0, h), (0, 1)))."""
    point: np.ndarray
    normal: np.ndarray

    def __post_init__(self):
        self.point, self.normal = _vec(self.point, "Plane.point"), _vec(self.normal, "Plane.normal")
        n = np.linalg.norm(self.normal)
        if n == 0 or self.normal.size != self.point.size:
            raise ConfigError("Plane.normal must be a non-zero vector of the point's dimension")
        self.normal = self.normal / n
        self.dim = self.point.size

    def sdf(self, p):
        return (p - self.point) @ self.normal

    def bounds(self):
        lo, hi = np.full(self.dim, -np.inf), np.full(self.dim, np.inf)
        for a in range(self.dim):  # axis-aligned half-spaces have one finite bound
            if abs(abs(self.normal[a]) - 1.0) < 1e-12:
                (hi if self.normal[a] > 0 else lo)[a] = self.point[a]
        return lo, hi


@dataclass
class Cylinder(Shape):
    """Capped cylinder along coordinate `axis` (0 x, 1 y, 2 z); in 2D a rectangle."""
    center: np.ndarray
    radius: float
    half_height: float
    axis: int = 1

    def __post_init__(self):
        self.center = _vec(self.center, "Cylinder.center")
        self.dim = self.center.size
        if not (self.radius > 0 and self.half_height > 0):
            raise ConfigError("Cylinder.radius and half_height must be > 0 m")
        if self.axis not in range(self.dim):
            raise ConfigError(f"Cylinder.axis = {self.axis} is out of range: valid 0..{self.dim - 1}")

    def sdf(self, p):
        d = p - self.center
        along = np.abs(d[:, self.axis]) - self.half_height
        rest = np.delete(d, self.axis, axis=1)
        radial = np.linalg.norm(rest, axis=1) - self.radius
        q = np.stack([radial, along], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def bounds(self):
        ext = np.full(self.dim, self.radius)
        ext[self.axis] = self.half_height
        return self.center - ext, self.center + ext


@dataclass
class Mesh(Shape):
    """A closed triangle mesh read by trimesh, scaled then translated. Its distance is measured to
    a dense sample of the surface (error below `spacing`), its sign by the nearest samples' normals.
    In a 2D scene the shape is the mesh's slice z = 0."""
    path: str
    scale: float = 1.0
    offset: tuple = (0.0, 0.0, 0.0)
    spacing: float = 0.0  # 0: 1/200 of the mesh's largest extent
    dim: int = field(default=3)

    def __post_init__(self):
        import trimesh
        p = Path(self.path)
        try:
            mesh = trimesh.load(str(p), force="mesh")
            if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
                raise ValueError("no triangles")
        except Exception as e:  # trimesh raises many types; all mean "unreadable"
            raise ConfigError(f"mesh {str(p)!r} cannot be read as a triangle mesh ({type(e).__name__}: {e})") from None
        if not mesh.is_watertight:
            raise ConfigError(f"mesh {str(p)!r} is not closed (watertight); a liquid or solid mesh must be")
        mesh.apply_scale(self.scale)
        mesh.apply_translation(np.resize(np.asarray(self.offset, float), 3))
        self._mesh = mesh
        ext = float(np.max(mesh.extents))
        h = self.spacing or ext / 100.0
        n = int(min(400_000, max(2_000, mesh.area / (h * h))))
        pts, face = trimesh.sample.sample_surface_even(mesh, n, seed=0) if hasattr(trimesh.sample, "sample_surface_even") else trimesh.sample.sample_surface(mesh, n)
        pts = np.vstack([pts, mesh.vertices])
        normals = np.vstack([mesh.face_normals[face], mesh.vertex_normals])
        from scipy.spatial import cKDTree
        self._tree, self._pts, self._normals = cKDTree(pts), pts, normals

    def sdf(self, p):
        q = np.zeros((p.shape[0], 3))
        q[:, :p.shape[1]] = p
        dist, idx = self._tree.query(q, k=4, workers=-1)
        d = q[:, None, :] - self._pts[idx]
        outside = np.einsum("nkc,nkc->nk", d, self._normals[idx]) > 0
        sign = np.where(outside.sum(axis=1) * 2 >= idx.shape[1], 1.0, -1.0)
        return sign * dist[:, 0]

    def bounds(self):
        lo, hi = self._mesh.bounds
        return lo[: self.dim], hi[: self.dim]

    def describe(self):
        return {"type": "Mesh", "path": str(self.path), "scale": self.scale, "offset": list(self.offset)}


def union_sdf(shapes, p: np.ndarray) -> np.ndarray:
    out = np.full(p.shape[0], np.inf)
    for s in shapes:
        out = np.minimum(out, s.sdf(p))
    return out

"""Emitters: a nozzle releases whole lattice layers of particles as the jet advances (flux =
speed·area), each placed where it would be had it left the nozzle mid-substep."""
from __future__ import annotations

import numpy as np


def _perp_basis(n: np.ndarray) -> np.ndarray:
    if n.size == 2:
        return np.array([[-n[1], n[0]]])
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return np.stack([t1, np.cross(n, t1)])


class NozzleSource:
    def __init__(self, nozzle, d0: float):
        self.nozzle, self.d0 = nozzle, d0
        self.center = np.asarray(nozzle.center, float)
        v = np.asarray(nozzle.velocity, float)
        self.speed = float(np.linalg.norm(v))
        self.normal = v / self.speed
        basis = _perp_basis(self.normal)
        k = int(np.ceil(nozzle.radius / d0))
        ax = (np.arange(-k, k) + 0.5) * d0
        grid = np.stack(np.meshgrid(*([ax] * len(basis)), indexing="ij"), -1).reshape(-1, len(basis))
        grid = grid[np.linalg.norm(grid, axis=1) <= nozzle.radius]
        self.disc = grid @ basis  # offsets in the nozzle plane
        self.phase = 0.0          # distance the jet has advanced since the last layer (m)

    def emit(self, t: float, dt: float):
        """Positions and velocity of the layers released during [t, t + dt) (or None)."""
        nz = self.nozzle
        if not (nz.start <= t < nz.end) or len(self.disc) == 0:
            return None
        p1 = self.phase + self.speed * dt
        k = int(p1 // self.d0)
        self.phase = p1 - k * self.d0
        if k == 0:
            return None
        travelled = p1 - self.d0 * np.arange(1, k + 1)
        pos = self.center + travelled[:, None, None] * self.normal + self.disc[None]
        return pos.reshape(-1, self.center.size), np.asarray(nz.velocity, float)

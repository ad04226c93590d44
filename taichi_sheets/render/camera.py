"""Camera presets: a look-at camera around the scene's target (the scene's `camera` hints), at a
distance that frames the domain, turned about the vertical axis for turntables."""
from dataclasses import dataclass

import numpy as np


@dataclass
class Camera:
    position: np.ndarray
    target: np.ndarray
    fov_deg: float = 38.0

    def basis(self):
        f = self.target - self.position
        f = f / np.linalg.norm(f)
        r = np.cross(f, [0.0, 1.0, 0.0])
        r = r / max(np.linalg.norm(r), 1e-12)
        u = np.cross(r, f)
        return f, r, u


def preset(size, hints: dict | None = None, angle: float = 0.0, elevation_deg: float = 28.0,
           distance: float = 1.7) -> Camera:
    """Look at the scene's target from `distance` × the domain's diagonal half-extent, raised by
    `elevation_deg`, turned by `angle` (rad) about the vertical axis."""
    size = np.asarray(size, float)
    hints = hints or {}
    target = np.asarray(hints.get("target", 0.5 * size), float)[:3]
    if target.size == 2:
        target = np.array([target[0], target[1], 0.0])
    r = distance * 0.5 * np.linalg.norm(size) * float(hints.get("zoom", 1.0))
    el = np.radians(float(hints.get("elevation_deg", elevation_deg)))
    az = angle + float(hints.get("azimuth", 0.0))
    pos = target + r * np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    return Camera(pos, target, float(hints.get("fov_deg", 38.0)))

"""Cameras: a look-at camera whose view direction comes from a preset or the scene's `camera` hints
(azimuth, elevation), and whose distance and aim are fitted so that a box (the domain during a run, the
liquid's bounds over every frame when a cache is rendered) stays in the picture: one camera for the
whole sequence, so a shot does not jump and nothing the liquid does leaves the frame. Turntables turn
the direction about the vertical axis at the distance that fits every angle."""
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

# name: (azimuth offset rad, elevation deg or None for the scene's); azimuth 0 looks along −z
VIEWS = {"three-quarter": (0.0, None), "front": (0.0, 8.0), "side": (0.5 * np.pi, 8.0), "top": (0.0, 89.0),
         "low": (0.0, 12.0), "high": (0.0, 55.0)}
MARGIN = 0.05   # fraction of the half-width left empty on each side


@dataclass
class Camera:
    position: np.ndarray
    target: np.ndarray
    fov_deg: float = 38.0   # vertical field of view

    def basis(self):
        f = self.target - self.position
        f = f / np.linalg.norm(f)
        r = np.cross(f, [0.0, 1.0, 0.0])
        if np.linalg.norm(r) < 1e-9:   # looking straight down: keep −z as the picture's up
            r = np.cross(f, [0.0, 0.0, -1.0])
        r = r / max(np.linalg.norm(r), 1e-12)
        u = np.cross(r, f)
        return f, r, u

    def project(self, x, aspect: float):
        """Image coordinates of points x (N, 3): (u, v) in [−1, 1] across the picture's width and
        height when in view, and their depth along the view (> 0 in front)."""
        f, r, u = self.basis()
        d = np.asarray(x, float).reshape(-1, 3) - self.position
        z = d @ f
        ty = np.tan(np.radians(self.fov_deg) / 2)
        zs = np.where(np.abs(z) < 1e-12, 1e-12, z)
        return (d @ r) / (zs * ty * aspect), (d @ u) / (zs * ty), z

    def describe(self) -> dict:
        return {"position": [float(c) for c in self.position], "target": [float(c) for c in self.target],
                "fov_deg": float(self.fov_deg)}


def _direction(az: float, el_deg: float) -> np.ndarray:
    el = np.radians(el_deg)
    return np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])


def _corners(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _fit_distance(c, target, w, tx, ty):
    """The least distance along w from target at which every point of c is in view (margins included)."""
    cam = Camera(target + w, target)
    _, r, u = cam.basis()
    rel = c - target
    along = rel @ w
    return float(np.max(along + np.maximum(np.abs(rel @ r) / tx, np.abs(rel @ u) / ty)))


def fit(lo, hi, az: float, el_deg: float, fov_deg: float, aspect: float, zoom: float = 1.0,
        distance: float | None = None) -> Camera:
    """The camera looking from direction (az, el) that keeps the box [lo, hi] in view, aimed so that
    the box's picture is centred; `distance` fixes it (turntables), `zoom` > 1 backs off."""
    c = _corners(lo, hi)
    w = _direction(az, el_deg)
    ty = np.tan(np.radians(fov_deg) / 2) * (1 - MARGIN)
    tx = ty * aspect
    target = 0.5 * (np.asarray(lo, float) + np.asarray(hi, float))
    for _ in range(4):   # perspective: re-centre the picture, then re-fit the distance
        dist = distance if distance is not None else _fit_distance(c, target, w, tx, ty)
        cam = Camera(target + dist * w, target, fov_deg)
        pu, pv, _ = cam.project(c, aspect)
        _, r, u = cam.basis()
        ty0 = np.tan(np.radians(fov_deg) / 2)
        target = target + dist * (0.5 * (pu.max() + pu.min()) * ty0 * aspect * r + 0.5 * (pv.max() + pv.min()) * ty0 * u)
    dist = (distance if distance is not None else _fit_distance(c, target, w, tx, ty)) * zoom
    return Camera(target + dist * w, target, fov_deg)


def _vec(text, name):
    try:
        v = np.array([float(t) for t in str(text).split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise ConfigError(f"{name} {text!r} is not valid: three numbers in metres, X,Y,Z (e.g. 0.1,0.05,0.3)")
    return v


@dataclass
class View:
    """What the user asked of the camera: a preset direction, or an explicit position and target."""
    name: str = "three-quarter"
    position: str | None = None      # "X,Y,Z" metres
    target: str | None = None
    fov_deg: float | None = None

    def __post_init__(self):
        if self.name not in VIEWS:
            raise ConfigError(f"--camera {self.name!r} is not valid: one of {', '.join(VIEWS)}")
        if (self.position is None) != (self.target is None):
            raise ConfigError("--camera-pos and --camera-target go together: give both (X,Y,Z in metres)")
        if self.fov_deg is not None and not (5.0 <= self.fov_deg <= 120.0):
            raise ConfigError(f"--fov {self.fov_deg} is out of range: valid range [5, 120] degrees")
        if self.position is not None:
            p, t = _vec(self.position, "--camera-pos"), _vec(self.target, "--camera-target")
            if np.linalg.norm(p - t) < 1e-9:
                raise ConfigError("--camera-pos and --camera-target are the same point: the camera needs a direction")

    def camera(self, lo, hi, hints: dict | None, aspect: float, angle: float = 0.0, turntable: bool = False) -> Camera:
        """The camera for box [lo, hi] turned by `angle` (rad) about the vertical axis."""
        hints = hints or {}
        fov = float(self.fov_deg or hints.get("fov_deg", 38.0))
        if self.position is not None:
            p, t = _vec(self.position, "--camera-pos"), _vec(self.target, "--camera-target")
            c, s = np.cos(angle), np.sin(angle)
            d = p - t
            return Camera(t + np.array([c * d[0] + s * d[2], d[1], -s * d[0] + c * d[2]]), t, fov)
        daz, el = VIEWS[self.name]
        el = float(hints.get("elevation_deg", 28.0)) if el is None else el
        az = float(hints.get("azimuth", 0.0)) + daz
        zoom = float(hints.get("zoom", 1.0))
        dist = None
        if turntable:   # one distance for every angle: the picture does not breathe as it turns
            ty = np.tan(np.radians(fov) / 2) * (1 - MARGIN)
            cs = _corners(lo, hi)
            mid = 0.5 * (np.asarray(lo, float) + np.asarray(hi, float))
            dist = max(_fit_distance(cs, mid, _direction(az + a, el), ty * aspect, ty)
                       for a in np.linspace(0, 2 * np.pi, 24, endpoint=False)) * 1.05
        return fit(lo, hi, az + angle, el, fov, aspect, zoom, dist)


def preset(size, hints: dict | None = None, angle: float = 0.0, aspect: float = 16 / 9) -> Camera:
    """The default view of a domain of `size`: the whole domain box in view."""
    from ..pictures import size3
    return View().camera(np.zeros(3), size3(size), hints, aspect, angle)

"""A fast particle preview image (NumPy splats, no graphics library): the liquid seen from the front
(or turned about the vertical axis), shaded by depth, in the material's colour on a dark backdrop."""
from __future__ import annotations

import numpy as np


def _box_blur(a: np.ndarray, k: int) -> np.ndarray:
    """Box filter of half-width k along both image axes (cumulative sums: O(pixels))."""
    for axis in (0, 1):
        pad = [(0, 0), (0, 0)]
        pad[axis] = (k + 1, k)
        c = np.cumsum(np.pad(a, pad), axis=axis)
        n = a.shape[axis]
        a = (np.take(c, np.arange(2 * k + 1, 2 * k + 1 + n), axis=axis)
             - np.take(c, np.arange(0, n), axis=axis)) / (2 * k + 1)
    return a


def render_particles(x: np.ndarray, size, color=(0.75, 0.88, 1.0), width: int = 480, height: int | None = None,
                     angle: float = 0.0, spacing: float | None = None) -> np.ndarray:
    """RGB uint8 image of particle positions x (N, 2|3) in a domain of extent `size` (m); splats
    are `spacing` (m, default: estimated from the particle count) wide so the liquid reads solid."""
    size = np.asarray(size, float)
    dim = x.shape[1] if len(x) else len(size)
    if height is None:
        height = max(16, int(round(width * size[1] / max(size[0], 1e-12))))
    img = np.zeros((height, width, 3))
    ys = np.linspace(0.18, 0.05, height)[:, None, None]  # backdrop gradient
    img[:] = ys * np.array([0.9, 0.95, 1.0])
    if len(x):
        c = 0.5 * size
        px, py = x[:, 0] - c[0], x[:, 1]
        depth = np.zeros(len(x))
        if dim == 3:
            ca, sa = np.cos(angle), np.sin(angle)
            pz = x[:, 2] - c[2]
            px, depth = ca * px + sa * pz, -sa * px + ca * pz
        span = max(size[0], size[2] if dim == 3 else 0.0) * (1.0 if angle == 0.0 else 1.15)
        scale = min(width / span, height / size[1])
        u = np.clip((px * scale + width / 2).astype(int), 0, width - 1)
        v = np.clip((height - 1 - py * scale).astype(int), 0, height - 1)
        acc = np.zeros((height, width))
        near = np.full((height, width), np.inf)
        np.add.at(acc, (v, u), 1.0)
        np.minimum.at(near, (v, u), depth)
        if spacing is None:
            spacing = (np.prod(size) * 0.1 / max(len(x), 1)) ** (1.0 / dim)
        k = max(1, int(round(0.6 * spacing * scale)))
        acc = _box_blur(acc, k) * (2 * k + 1) ** 2 / max(1.0, (spacing * scale) ** 2)
        if dim == 3:
            acc = acc / max(1.0, size[2] / spacing * 0.25)
        cover = 1.0 - np.exp(-2.0 * acc)
        d = np.where(np.isfinite(near), near, 0.0)
        shade = 0.55 + 0.45 * (1.0 - (d - d.min()) / max(np.ptp(d), 1e-12)) if dim == 3 else 1.0
        col = np.asarray(color)[None, None, :] * (0.35 + 0.65 * (shade if np.ndim(shade) == 0 else shade[..., None]))
        img = img * (1.0 - cover[..., None]) + col * cover[..., None]
    return (np.clip(img, 0.0, 1.0) ** (1 / 2.2) * 255).astype(np.uint8)


def render_spheres(x: np.ndarray, radius: float, camera, size, color=(0.75, 0.88, 1.0), width: int = 640,
                   height: int = 360) -> np.ndarray:
    """A fast look at 3D particles: each a shaded sphere of `radius` (m) seen through `camera` (a
    render.camera.Camera), z-buffered, on a plain backdrop (NumPy only)."""
    img = np.zeros((height, width, 3))
    img[:] = np.linspace(0.22, 0.08, height)[:, None, None] * np.array([0.9, 0.95, 1.0])
    if len(x) == 0:
        return (img ** (1 / 2.2) * 255).astype(np.uint8)
    f, r, u = camera.basis()
    rel = np.asarray(x, float) - camera.position
    z = rel @ f
    ok = z > 1e-6
    rel, z = rel[ok], z[ok]
    th = np.tan(np.radians(camera.fov_deg) / 2)
    sx = (rel @ r) / (z * th) * (height / 2) + width / 2
    sy = height / 2 - (rel @ u) / (z * th) * (height / 2)
    rp = radius / (z * th) * (height / 2)                  # radius in pixels
    R = int(np.clip(np.ceil(np.percentile(rp, 90)), 1, 6))
    zbuf = np.full((height, width), np.inf)
    nz = np.zeros((height, width, 3))
    light = np.array([0.45, 0.8, 0.35])
    light /= np.linalg.norm(light)
    for oy in range(-R, R + 1):
        for ox in range(-R, R + 1):
            px, py = np.round(sx).astype(int) + ox, np.round(sy).astype(int) + oy
            dx_, dy_ = (px - sx) / np.maximum(rp, 0.5), (py - sy) / np.maximum(rp, 0.5)
            q = dx_ ** 2 + dy_ ** 2
            m = (q < 1.0) & (px >= 0) & (px < width) & (py >= 0) & (py < height)
            if not m.any():
                continue
            depth = z[m] - radius * np.sqrt(1.0 - q[m])
            idx = py[m] * width + px[m]
            flat = zbuf.reshape(-1)
            order = np.argsort(-depth)                       # far first, so the nearest wins
            flat[idx[order]] = np.minimum(flat[idx[order]], depth[order])
            win = flat[idx] == depth
            nrm = (dx_[m, None] * r - dy_[m, None] * u - np.sqrt(1.0 - q[m])[:, None] * f)
            nz.reshape(-1, 3)[idx[win]] = nrm[win]
    hit = np.isfinite(zbuf)
    lam = np.clip(nz @ light, 0.0, 1.0)
    shade = (0.25 + 0.75 * lam)[..., None] * np.asarray(color)[None, None]
    img[hit] = shade[hit]
    return (np.clip(img, 0.0, 1.0) ** (1 / 2.2) * 255).astype(np.uint8)

"""Crown splash: a water drop hits a thin liquid film (SI units). The film is a few particles deep,
so the crown wall it throws up is a thin sheet: the case the sheet preservation exists for."""
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.shapes import Box, Sphere

SUMMARY = "a water drop (8 mm, 2.5 m/s) hits a thin film and throws up a crown-shaped sheet"


def build(dim: int = 3, diameter: float = 0.008, film: float = 0.15, speed: float = 2.5,
          width: float = 4.0, height: float = 2.0, gap: float = 0.05, jitter: float = 0.5) -> Scene:
    """`diameter` of the drop (m); `film` depth, `width` and `height` of the domain and the `gap`
    between drop and film, all as multiples of the diameter; impact `speed` (m/s); `jitter` (d0, 0–0.5)
    of the drop's seeded particles (`LiquidBody.jitter`: on a lattice the spreading drop opens seams
    along the planes through its centre; the film stays a lattice, which keeps it whole)."""
    D = diameter
    W, H = width * D, height * D
    h_film = film * D
    yc = h_film + gap * D + 0.5 * D
    if dim == 2:
        size, c, v, film_hi = (W, H), (0.5 * W, yc), (0.0, -speed), (W, h_film)
    else:
        size, c, v, film_hi = (W, H, W), (0.5 * W, yc, 0.5 * W), (0.0, -speed, 0.0), (W, h_film, W)
    return Scene("crown", dim, size,
                 liquids=[LiquidBody(Box((0.0,) * dim, film_hi)), LiquidBody(Sphere(c, 0.5 * D), v, jitter=jitter)],
                 res=64, frames=16, fps=1000.0, description=SUMMARY,
                 params=dict(diameter=diameter, film=film, speed=speed, width=width, height=height, gap=gap,
                             jitter=jitter),
                 camera=dict(tank="glass"))   # the film fills a glass dish

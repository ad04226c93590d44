"""A water jet strikes a small flat disc and spreads beyond its edge as a free, thin radial sheet
(a Savart sheet). Without sheet preservation the free sheet tears into drops within a few cells;
when the jet stops (`jet_time`) the sheet loses its supply and must still break up."""
from taichi_sheets.scene import Nozzle, Scene, Solid
from taichi_sheets.shapes import Cylinder

SUMMARY = "a water jet (4 mm, 2 m/s) strikes a small disc and spreads as a thin radial sheet"


def build(dim: int = 3, jet_diameter: float = 0.004, speed: float = 2.0, plate: float = 1.5,
          width: float = 12.0, height: float = 6.0, jet_time: float = 1.0) -> Scene:
    """`jet_diameter` (m) and `speed` (m/s) of the jet; the disc's diameter `plate`, the domain
    `width` and `height` as multiples of the jet diameter; the jet runs for `jet_time` s."""
    Dj = jet_diameter
    W, H = width * Dj, height * Dj
    y_plate = 0.45 * H
    thick = 0.5 * Dj
    if dim == 2:
        size, plate_c, nz_c, nz_v = (W, H), (0.5 * W, y_plate - 0.5 * thick), (0.5 * W, H - 0.5 * Dj), (0.0, -speed)
    else:
        size = (W, H, W)
        plate_c, nz_c, nz_v = (0.5 * W, y_plate - 0.5 * thick, 0.5 * W), (0.5 * W, H - 0.5 * Dj, 0.5 * W), \
            (0.0, -speed, 0.0)
    return Scene("sheet", dim, size,
                 solids=[Solid(Cylinder(plate_c, 0.5 * plate * Dj, 0.5 * thick, axis=1))],
                 emitters=[Nozzle(nz_c, nz_v, 0.5 * Dj, 0.0, jet_time)],
                 res=64, frames=40, fps=500.0, description=SUMMARY,
                 params=dict(jet_diameter=jet_diameter, speed=speed, plate=plate, width=width, height=height,
                             jet_time=jet_time, plate_top=y_plate),
                 camera=dict(nozzle=True))

"""Dam break: a column a wide and 2a tall collapses along a dry floor (Martin & Moyce 1952)."""
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.shapes import Box

SUMMARY = "a water column a × 2a collapses along a 4a-long tank (2D; 3D as a slab)"


def build(dim: int = 2, a: float = 0.146, length: float = 4.0, height: float = 2.5,
          slab: float = 0.5) -> Scene:
    """Column width `a` (m); tank `length`·a long and `height`·a tall; in 3D `slab`·a deep."""
    size = (length * a, height * a) if dim == 2 else (length * a, height * a, slab * a)
    hi = (a, 2 * a) if dim == 2 else (a, 2 * a, slab * a)
    return Scene("dam-break", dim, size, liquids=[LiquidBody(Box((0.0,) * dim, hi))], res=64, frames=40,
                 fps=50, description=SUMMARY,
                 params=dict(a=a, length=length, height=height, slab=slab),
                 camera=dict(tank="glass"))

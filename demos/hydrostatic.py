"""A tank of water at rest: the pressure must balance gravity exactly, so nothing should move."""
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.shapes import Box

SUMMARY = "a tank of water at rest; the solver must keep it still (hydrostatic balance)"


def build(dim: int = 2, width: float = 1.0, depth: float = 0.5, height: float = 0.75) -> Scene:
    """width × height tank (m), water `depth` deep."""
    size = (width, height) if dim == 2 else (width, height, width)
    lo = (0.0,) * dim
    hi = (width, depth) if dim == 2 else (width, depth, width)
    return Scene("hydrostatic", dim, size, liquids=[LiquidBody(Box(lo, hi))], res=32, frames=48, fps=24,
                 description=SUMMARY, params=dict(width=width, depth=depth, height=height), camera=dict(tank="glass"))

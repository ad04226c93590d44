"""Liquid presets in SI units (sources: `taichi_sheets/reference/materials.csv`)."""
from __future__ import annotations

from dataclasses import dataclass

from .config import Validated, param


@dataclass(frozen=True)
class Liquid(Validated):
    prefix = "material."
    name: str = "water"
    density: float = param(1000.0, 0.0, 1e5, lo_open=True, unit="kg/m³", doc="mass density ρ")
    viscosity: float = param(1e-3, 0.0, 1e6, unit="Pa·s", doc="dynamic viscosity μ")
    surface_tension: float = param(0.0728, 0.0, 10.0, unit="N/m", doc="surface tension σ")
    color: tuple = (0.75, 0.88, 1.0)  # absorption tint for previews and renders (linear RGB)


WATER = Liquid("water", 1000.0, 1e-3, 0.0728, (0.75, 0.88, 1.0))
BLOOD = Liquid("blood", 1060.0, 3.5e-3, 0.055, (0.55, 0.02, 0.03))
HONEY = Liquid("honey", 1420.0, 10.0, 0.055, (0.95, 0.62, 0.15))  # ≈ 20 °C; 2-60 Pa·s over 40-14 °C

PRESETS = {m.name: m for m in (WATER, BLOOD, HONEY)}

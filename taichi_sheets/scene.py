"""A scene as plain data: domain, liquids, static solids, emitters. No Taichi fields live here.

The domain is the box [0, size] (metres); y is up and gravity acts along −y. Its walls are solid
and free-slip. A 2D scene is the (x, y) plane.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .materials import WATER, Liquid
from .shapes import Shape

MAX_LIQUIDS = 16  # distinct viscosities per scene (4 bits of the particle flags)


@dataclass
class LiquidBody:
    """Liquid filling `shape` ∩ domain at t = 0, moving at `velocity` (m/s); `viscosity` (Pa·s) its own
    dynamic viscosity (None: the scene material's). Liquids share the material's density and σ.
    `jitter` (d0, 0–0.5): random offset per axis of this body's seeded particles (None:
    `SolverParams.jitter`). A lattice has no particle on the planes through a symmetric body's centre
    (its rows straddle them) and a radial flow never carries one across, so a drop spreading into a
    lamella opens seams along them; 0.5 (anywhere in each particle's d0 cube) closes them."""
    shape: Shape
    velocity: tuple = (0.0, 0.0, 0.0)
    viscosity: float | None = None
    jitter: float | None = None


@dataclass
class Solid:
    """A static collider."""
    shape: Shape


@dataclass
class Nozzle:
    """Emits a jet through a disc (2D: a segment) of `radius` at `center`, travelling at `velocity`
    (m/s, normal to the disc) between `start` and `end` (s). Flux = |velocity|·area.

    Pulsed (`pulse_hz` > 0, an artery's beat): the speed is |velocity|·w(t) with, at the phase
    φ = frac((t − start)·pulse_hz), w = diastole + (1 − diastole)·sin²(πφ/systole) while φ < systole
    (the systolic spurt) and w = diastole after it."""
    center: tuple
    velocity: tuple
    radius: float
    start: float = 0.0
    end: float = float("inf")
    pulse_hz: float = 0.0   # beats per second (0: a steady jet)
    systole: float = 0.35   # the spurt's share of a beat
    diastole: float = 0.0   # the flow between spurts, as a fraction of the peak
    viscosity: float | None = None  # Pa·s of the liquid it pours (None: the scene material's)

    def __post_init__(self):
        for name, v, lo, hi in (("pulse_hz", self.pulse_hz, 0.0, 100.0), ("systole", self.systole, 1e-3, 1.0),
                                ("diastole", self.diastole, 0.0, 1.0)):
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"Nozzle.{name} = {v} is out of range: valid range [{lo:g}, {hi:g}]")

    def factor(self, t: float) -> float:
        """w(t): the speed's fraction of |velocity| at time t (1 for a steady jet)."""
        if self.pulse_hz <= 0.0:
            return 1.0
        phi = ((t - self.start) * self.pulse_hz) % 1.0
        if phi < self.systole:
            return self.diastole + (1.0 - self.diastole) * math.sin(math.pi * phi / self.systole) ** 2
        return self.diastole


@dataclass
class Bubbles:
    """`count` small air bubbles of `radius` (m, well below a cell) seeded at random inside `region`
    where it holds liquid (SPEC §12); `entrain` > 0 also traps bubbles wherever the liquid closes on
    itself (a fold, a rope landing on its pile): that share of the air squeezed out of the closing
    gap stays behind as bubbles of this radius (a look parameter, 0..1; not measured)."""
    region: Shape
    count: int
    radius: float
    entrain: float = 0.0


@dataclass
class Scene:
    name: str
    dim: int
    size: tuple                      # domain extent, m
    liquids: list = field(default_factory=list)
    solids: list = field(default_factory=list)
    emitters: list = field(default_factory=list)
    bubbles: list = field(default_factory=list)
    material: Liquid = WATER
    res: int = 64                    # default cells across the longest side
    frames: int = 48
    fps: float = 24.0
    description: str = ""
    params: dict = field(default_factory=dict)  # the build() arguments that made it
    camera: dict = field(default_factory=dict)   # hints for renderers
    solver: dict = field(default_factory=dict)   # the scene's own solver defaults ({--set key: value}); --set wins

    def validate(self) -> None:
        if self.dim not in (2, 3):
            raise ConfigError(f"scene {self.name!r}: dim = {self.dim} is not valid: one of 2, 3")
        size = np.asarray(self.size, float)
        if size.size != self.dim or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise ConfigError(f"scene {self.name!r}: domain size {tuple(self.size)} must be {self.dim} "
                              "positive lengths in m")
        for kind, items in (("liquid", self.liquids), ("solid", self.solids)):
            for i, item in enumerate(items):
                s = item.shape
                if s.dim != self.dim and not (type(s).__name__ == "Mesh"):
                    raise ConfigError(f"{kind} {i} ({type(s).__name__}) has {s.dim} components; "
                                      f"the scene is {self.dim}D")
                lo, hi = s.bounds()
                lo, hi = np.asarray(lo)[: self.dim], np.asarray(hi)[: self.dim]
                if np.any(hi <= 0) or np.any(lo >= size):
                    raise ConfigError(f"{kind} {i} ({type(s).__name__}, bounds {np.round(lo, 4).tolist()}"
                                      f"..{np.round(hi, 4).tolist()} m) lies outside the domain "
                                      f"[0, {list(map(float, size))}] m")
        for i, lb in enumerate(self.liquids):
            v = np.asarray(lb.velocity, float)
            if not np.all(np.isfinite(v)) or np.linalg.norm(v) > 1e3:
                raise ConfigError(f"liquid {i} velocity {tuple(lb.velocity)} must be finite and below "
                                  "1000 m/s")
            if lb.jitter is not None and not 0.0 <= float(lb.jitter) <= 0.5:
                raise ConfigError(f"liquid {i} jitter = {lb.jitter} is out of range: valid range [0, 0.5] d0")
        for i, e in enumerate(self.emitters):
            c, v = np.asarray(e.center, float), np.asarray(e.velocity, float)
            if c.size != self.dim or v.size != self.dim:
                raise ConfigError(f"emitter {i}: center and velocity need {self.dim} components")
            if np.any(c < 0) or np.any(c > size):
                raise ConfigError(f"emitter {i}: center {c.tolist()} lies outside the domain [0, "
                                  f"{list(map(float, size))}] m")
            if not (0 < np.linalg.norm(v) <= 1e3) or not (e.radius > 0):
                raise ConfigError(f"emitter {i}: speed must be in (0, 1000] m/s and radius > 0 m")
            if not (e.end > e.start >= 0):
                raise ConfigError(f"emitter {i}: window [{e.start}, {e.end}] s must have 0 <= start < end")
        self._validate_bubbles()
        self._validate_viscosities()

    def _validate_viscosities(self) -> None:
        for kind, items in (("liquid", self.liquids), ("emitter", self.emitters)):
            for i, item in enumerate(items):
                mu = item.viscosity
                if mu is not None and not (isinstance(mu, (int, float)) and math.isfinite(mu) and 0 <= mu <= 1e6):
                    raise ConfigError(f"{kind} {i}: viscosity = {mu!r} Pa·s is out of range: valid range [0, 1e6] "
                                      "Pa·s (or None: the material's)")
        if len(self.viscosities()) > MAX_LIQUIDS:
            raise ConfigError(f"scene {self.name!r}: {len(self.viscosities())} different viscosities; at most "
                              f"{MAX_LIQUIDS} per scene")

    def viscosities(self) -> list:
        """The scene's distinct dynamic viscosities (Pa·s), the material's first: a particle carries its
        index (particles.LIQUID_SHIFT)."""
        out = [float(self.material.viscosity)]
        for item in list(self.liquids) + list(self.emitters):
            mu = getattr(item, "viscosity", None)
            if mu is not None and float(mu) not in out:
                out.append(float(mu))
        return out

    def viscosity_index(self, item) -> int:
        """The index into `viscosities()` of a liquid body's or a nozzle's liquid."""
        mu = getattr(item, "viscosity", None)
        return 0 if mu is None else self.viscosities().index(float(mu))

    def _validate_bubbles(self) -> None:
        for i, b in enumerate(self.bubbles):
            if not (isinstance(b.count, (int, np.integer)) and 0 <= b.count <= 1_000_000):
                raise ConfigError(f"bubbles {i}: count = {b.count!r} is out of range: valid range [0, 1000000]")
            if not (0.0 <= b.entrain <= 1.0):
                raise ConfigError(f"bubbles {i}: entrain = {b.entrain!r} is out of range: valid range [0, 1]")
            if not (0 < b.radius <= 0.01):
                raise ConfigError(f"bubbles {i}: radius = {b.radius!r} m is out of range: valid range (0, 0.01] m")
        if len({b.radius for b in self.bubbles}) > 1:
            raise ConfigError("bubbles: one radius per scene (give every Bubbles the same radius)")

    def describe(self) -> dict:
        return {
            "name": self.name, "dim": self.dim, "size_m": list(map(float, self.size)),
            "material": {"name": self.material.name, "density_kg_m3": self.material.density,
                         "viscosity_pa_s": self.material.viscosity,
                         "surface_tension_n_m": self.material.surface_tension},
            "liquids": [{"shape": l.shape.describe(), "velocity_m_s": list(l.velocity),
                         **({"viscosity_pa_s": l.viscosity} if l.viscosity is not None else {}),
                         **({"jitter_d0": l.jitter} if l.jitter is not None else {})}
                        for l in self.liquids],
            "solids": [{"shape": s.shape.describe()} for s in self.solids],
            "emitters": [vars(e) | {"center": list(e.center), "velocity": list(e.velocity)} for e in self.emitters],
            "bubbles": [{"region": b.region.describe(), "count": b.count, "radius_m": b.radius,
                         "entrain": b.entrain} for b in self.bubbles],
            "params": self.params,
            "solver": dict(self.solver),
            "camera": {k: (list(v) if isinstance(v, (tuple, list)) else v) for k, v in self.camera.items()},
        }

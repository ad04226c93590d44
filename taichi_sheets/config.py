"""Solver parameters: frozen dataclasses in SI units with the paper's defaults, validated on creation.

Every field carries its unit, its valid range and a one-line meaning, so that a bad value (from a
scene file or `--set KEY=VALUE`) is reported as one line naming the key and its range (SPEC §7).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from .errors import ConfigError


def param(default, lo=None, hi=None, *, unit: str = "", doc: str = "", lo_open: bool = False,
          hi_open: bool = False, choices: tuple | None = None):
    """A dataclass field with its unit, meaning and valid range [lo, hi] (open where marked)."""
    return field(default=default, metadata=dict(lo=lo, hi=hi, unit=unit, doc=doc, lo_open=lo_open,
                                                hi_open=hi_open, choices=choices))


def range_text(meta: dict) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(str(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") else "["
    right = ")" if meta.get("hi_open") else "]"
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is None and hi is None:
        return "any finite value"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}{unit}"


def check_value(key: str, value: Any, meta: dict) -> None:
    """Raise ConfigError unless `value` lies in the field's range (booleans and strings by choice)."""
    choices = meta.get("choices")
    if choices is not None:
        if value not in choices:
            raise ConfigError(f"{key} = {value!r} is not valid: {range_text(meta)}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if not math.isfinite(value):
        raise ConfigError(f"{key} = {value!r} is not finite: valid range {range_text(meta)}")
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value < lo or (meta.get("lo_open") and value == lo))) or \
          (hi is not None and (value > hi or (meta.get("hi_open") and value == hi)))
    if bad:
        raise ConfigError(f"{key} = {value!r} is out of range: valid range {range_text(meta)}")


class Validated:
    """Mixin: check every field's range after construction; nested configs check themselves."""
    prefix = ""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Validated):
                continue
            if f.type in ("int",) and not isinstance(v, bool) and isinstance(v, float) and v.is_integer():
                object.__setattr__(self, f.name, int(v))
                v = int(v)
            check_value(self.prefix + f.name, v, f.metadata)


@dataclass(frozen=True)
class PressureParams(Validated):
    """Pressure projection (SPEC §1.9): ghost-fluid free surface, fractional solid faces, MGPCG."""
    prefix = "pressure."
    tol: float = param(1e-6, 0.0, 1e-1, lo_open=True, unit="× max|u|",
                       doc="stop CG when max|Δx·div u| in liquid cells is below tol·max|u|")
    max_iters: int = param(400, 1, 100000, doc="CG iteration limit; reaching it is reported in stats")
    theta_min: float = param(0.01, 0.0, 0.5, lo_open=True,
                             doc="smallest ghost-fluid surface fraction θ (keeps 1/θ bounded)")
    mg_smooth: int = param(2, 1, 20, doc="smoothing sweeps before and after each coarse correction")
    mg_coarse_smooth: int = param(30, 1, 1000, doc="Jacobi sweeps on the coarsest multigrid level")
    mg_omega: float = param(0.67, 0.0, 1.0, lo_open=True, doc="damping factor of the Jacobi smoother")
    mg_smoother: str = param("gauss-seidel", choices=("jacobi", "gauss-seidel"),
                             doc="multigrid smoother: red-black Gauss–Seidel (5 CG iterations where damped "
                             "Jacobi takes 8 at the same tolerance, crown 64³) or damped Jacobi")
    volume_correction: bool = param(True, choices=(True, False),
                                    doc="PI control of the liquid volume (SPEC §1.9)")
    volume_deadband: float = param(1e-4, 0.0, 0.1, unit="× V0",
                                   doc="relative volume error the PI controller ignores (neither acts nor "
                                   "integrates): a tank at rest measures round-off, and integrating it winds up")
    volume_max_shift: float = param(0.1, 0.0, 1.0, lo_open=True, unit="Δx per substep",
                                    doc="largest mean shift of the free surface the controller may ask of one "
                                    "substep (its volume change passes through the surface cells: a nearly full "
                                    "tank has few); while it saturates it stops integrating (anti-windup)")
    multigrid: bool = param(True, choices=(True, False),
                            doc="multigrid preconditioner (false: Jacobi-preconditioned CG)")
    density_correction: float = param(1.0, 0.0, 1.0, unit="per substep",
                                      doc="share of the over-density max(ρ − 1, 0) moved out of each liquid cell "
                                      "per substep by displacing particles along −∇φ (one more solve with the "
                                      "projection's matrix; velocities untouched); 0 = off")
    density_deadband: float = param(1e-4, 0.0, 0.5, doc="over-density the density correction leaves alone (a "
                                    "tank at rest reads ρ − 1 ~ 1e-6 of round-off; moving particles by it stirs the tank)")
    density_tol: float = param(0.05, 0.0, 1.0, lo_open=True, unit="× max over-density",
                               doc="CG tolerance of the density correction's solve")
    density_max_shift: float = param(0.25, 0.0, 1.0, lo_open=True, unit="Δx per substep",
                                     doc="largest displacement component the density correction applies")


@dataclass(frozen=True)
class SheetParams(Validated):
    """Thin-sheet preservation (SPEC §1.3–1.5, §2; Ando Eq. 12, 17–24, Alg. 1); defaults [ref]."""
    prefix = "sheets."
    enabled: bool = param(True, choices=(True, False), doc="insert and remove particles in thin sheets")
    radius: float = param(2.0, 1.0, 3.0, unit="Δx",
                          doc="support of the density (Eq. 12, 4·d0) and covariance (Eq. 17–19) kernels")
    alpha_surface: float = param(0.7, 0.0, 1.0, lo_open=True,
                                 doc="α_∂Ω: particles with ρ ≤ α_∂Ω get anisotropy (Eq. 17–19)")
    beta_thin: float = param(0.2, 0.0, 1.0, lo_open=True, doc="thin if σ3 ≤ β_thin·σ1 in 3D (Eq. 20)")
    beta_thin_2d: float = param(0.1, 0.0, 1.0, lo_open=True, doc="thin if σ2 ≤ β·σ1 in 2D (Eq. 20)")
    beta_min: float = param(0.8, 0.1, 2.0, unit="d0",
                            doc="β_min: shortest pair distance for insertion; empty radius at the midpoint (Eq. 23)")
    beta_max: float = param(3.5, 1.0, 4.0, unit="d0", doc="β_max: longest pair distance for insertion")
    poisson_radius: float = param(0.8, 0.1, 2.0, unit="d0",
                                  doc="inserted particles are at least this far apart (Eq. 21–22)")
    remove_density: float = param(0.3, 0.0, 1.0, doc="an inserted particle denser than this and not thin "
                                  "may be removed (Eq. 24)")
    beta_dist: float = param(0.2, 0.0, 1.0, unit="d0",
                             doc="β_dist: an inserted particle closer than this to another may be removed (Eq. 24)")
    remove_probability: float = param(0.5, 0.0, 1.0, doc="chance per substep that a removable particle goes")
    min_mass: float = param(0.25, 0.0, 0.67, unit="full particles",
                            doc="lighter particles do not parent insertions, so a sheet that nothing feeds "
                            "thins out and ruptures instead of hanging forever (SPEC §2)")


@dataclass(frozen=True)
class CorrectionParams(Validated):
    """Anisotropic position correction (SPEC §4, Ando §5.2 Eq. 18): weak springs even the spacing."""
    prefix = "correction."
    enabled: bool = param(True, choices=(True, False), doc="apply the position correction")
    stiffness: float = param(50.0, 0.0, 1000.0, unit="1/s",
                             doc="spring stiffness k (the reference program's 50; higher damps motion)")
    reynolds_limited: bool = param(True, choices=(True, False),
                                   doc="scale the stiffness by min(1, Re_Δ), Re_Δ = ρ·max|u|·Δx/μ where the viscous "
                                   "solve runs: below 1 it damps the particle-scale noise that clumps particles "
                                   "faster than the flow makes it, and the springs would only move the liquid "
                                   "themselves (an overdamped drop, Re_Δ 4e-4, relaxed 1.42× too fast)")
    max_stretch: float = param(4.0, 1.0, 100.0, doc="clamp of the frame stretch σ1/σk (std-dev ratio) in G_i")
    resample_radius: float = param(1.0, 0.5, 4.0, unit="particle radii",
                                   doc="sharp-kernel support of the velocity re-sampling")


class _Switch(Validated):
    """A stage switched auto|true|false (`enabled`); the usual spellings of true and false are accepted."""

    def __post_init__(self):
        e = str(self.enabled).strip().lower()
        e = {"1": "true", "yes": "true", "on": "true", "0": "false", "no": "false", "off": "false"}.get(e, e)
        object.__setattr__(self, "enabled", e)
        super().__post_init__()


@dataclass(frozen=True)
class ViscosityParams(_Switch):
    """Implicit variational viscosity (SPEC §11, Batty & Bridson 2008); μ from the material."""
    prefix = "viscosity."
    enabled: str = param("auto", choices=("auto", "true", "false"),
                         doc="auto: solve where the grid Fourier number ν·T/Δx² of the scene reaches auto_fourier")
    auto_fourier: float = param(0.1, 0.0, None, lo_open=True,
                                doc="ν·T/Δx² (T the scene's duration) from which `auto` turns the solve on")
    method: str = param("variational", choices=("variational", "laplacian"),
                        doc="full stress 2μD(u) (right), or the component-wise Laplacian (wrong at free surfaces)")
    wall_slip: bool = param(False, choices=(True, False),
                            doc="free slip at walls and colliders in the viscous solve (default no-slip)")
    film_drag: bool = param(True, choices=(True, False),
                            doc="liquid thinner than a cell along a no-slip domain wall is sheared across its own "
                            "thickness h (drag 3ν/h² on its mean speed), not the grid's Δx/2")
    tol: float = param(1e-5, 0.0, 1e-1, lo_open=True, unit="× max|u|",
                       doc="stop CG when max|residual| is below tol·max|u*| (m/s)")
    max_iters: int = param(2000, 1, 1000000, doc="CG iteration limit; reaching it is reported in stats")
    warm_start: bool = param(True, choices=(True, False),
                             doc="start CG from the last substep's viscous change (scaled by the dt ratio), not 0")
    coupling: str = param("split", choices=("split", "stokes"),
                          doc="split: pressure, viscosity, pressure (Batty & Bridson 2008); stokes: pressure "
                          "and viscosity in one solve (Larionov et al. 2017), which balances the surface's "
                          "normal stress −p + 2μ∂u_n/∂n = σκ as one condition")
    stokes_solver: str = param("minres", choices=("minres", "cg"),
                               doc="the coupled solve's method: MINRES on the velocity-pressure saddle point with "
                               "V-cycles (velocity per component, pressure with the Cahouet-Chabard viscous term), "
                               "or Jacobi-preconditioned CG on the stress-pressure dual (the reference; slower)")
    preconditioner: str = param("jacobi", choices=("jacobi", "multigrid"),
                                doc="CG preconditioner: the diagonal, or a Gauss-Seidel V-cycle per velocity "
                                "component (3D honey blob at 48: 27/33 iterations vs 80/146 at 10/150 Pa·s, 1.3x "
                                "slower at 10 Pa·s, as fast at 150; 1.4-1.8x faster on the 2D film and rotation cases "
                                "with Jacobi smoothing)")


@dataclass(frozen=True)
class SurfaceTensionParams(_Switch):
    """Surface tension as a ghost-fluid pressure jump σκ (SPEC §10); σ from the material."""
    prefix = "surface_tension."
    enabled: str = param("auto", choices=("auto", "true", "false"),
                         doc="auto: where the grid Bond number ρgΔx²/σ is at most auto_bond")
    auto_bond: float = param(1.0, 0.0, None, lo_open=True,
                             doc="ρgΔx²/σ up to which `auto` turns tension on (1: the capillary length is a cell)")
    max_curvature: float = param(1.0, 0.1, 10.0, unit="(d − 1)/Δx",
                                 doc="clamp of |κ| (1: a drop two cells across); keeps lone particles stable")
    flip_alpha_surface: float = param(0.5, 0.0, 1.0, doc="FLIP fraction of Eq. 16 within a cell of the surface "
                                      "while tension acts (FLIP keeps its particle noise, which tension turns into "
                                      "spurious currents of a static drop: 15 % of √(σ/ρR) at α = 0.95, ≤ 5 % at 0.5)")
    curvature: str = param("heights", choices=("heights", "levelset"),
                           doc="κ from height functions where the surface allows them (else the level set's ∇·n), "
                           "or the level set's ∇·n everywhere")
    smoothing: int = param(2, 0, 8, doc="passes of the 3^d surface-weighted average A of κ (particle noise in ρ) "
                           "with smoothing_filter=box; 0: raw κ (either filter)")
    smoothing_filter: str = param("auto", choices=("auto", "dispersion", "sharp", "flat", "box"),
                                  doc="flat: (11A + 26A² − 21A³)/16 of κ, long waves kept (response 1 − O(k⁴)), "
                                  "3-cell waves and the 2-cell checkerboard taken out; sharp: the same zeros, and "
                                  "long waves lifted by what the heights' fit loses (1 − 1.48(1 − a)): 2D mode-2 "
                                  "period 3.5 → 1.3 % long at 16 cells, but 3D spurious currents 4.4 → 8.2 %; "
                                  "dispersion: sharp, and where κ came from heights also lifted by what the "
                                  "discrete step loses (projection and interpolation, 1 − 0.21θ² at θ = kΔx), so a "
                                  "capillary wave's ω is right (16 cells per wavelength: first substep's ω² 0.959 → "
                                  "0.9945 of σk³/ρ; 2D mode-2 period at 16 / 32 cells 1.3 / 1.1 → 0.05 / 0.4 % long, "
                                  "but drops under 16 cells across over-lifted: 8 cells 3.8 → 8.8 % short); "
                                  "auto: dispersion in 2D with heights, else flat; box: A^smoothing (each pass "
                                  "also flattens a drop's mode 2: 2 passes put its period 5.8 % long at 16 cells)")
    smoothing_max_oh: float = param(1.0, 0.0, None, lo_open=True,
                                    doc="κ is averaged only below this grid Ohnesorge number μ/√(ρσΔx) of a viscous "
                                    "scene: above it the viscous solve damps the grid-scale capillary noise itself, "
                                    "and the averaging would flatten the shapes tension acts on (an overdamped drop "
                                    "at 8 cells across, fitted over t·s ∈ [0.3, 2], relaxed 21 % slow with one pass, 35 % "
                                    "with two)")
    cfl: float = param(1.0, 0.0, 2.0, lo_open=True, unit="× √(ρΔx³/(2πσ))",
                       doc="the capillary time-step limit's factor (explicit tension, Brackbill et al. 1992)")
    viscous_cfl: float = param(0.0, 0.0, 100.0, unit="× μΔx/σ",
                               doc="where the viscous solve runs, the capillary limit is at least this × μΔx/σ (the "
                               "grid's capillary waves are overdamped and relax at ~σ/(μΔx); Galusinski & Vigneaux "
                               "2008's viscous term); 0: off")


@dataclass(frozen=True)
class AdaptiveParams(Validated):
    """Adaptive sampling (SPEC §3, Ando Alg. 2): merge particles deep in the liquid, split them near
    its surface. Depths count cells to the nearest cell that is not liquid (air, solid, a wall)."""
    prefix = "adaptive."
    enabled: bool = param(False, choices=(True, False),
                          doc="merge and split particles (scenes with deep liquid switch it on)")
    level_max: int = param(0, 0, 64, doc="ℓ_max, the most base particles one may stand for (0: 8 in 3D, 4 in 2D)")
    merge_depth: int = param(3, 2, 16, unit="cells", doc="particles merge where the nearest non-liquid cell is "
                             "at least this far")
    split_depth: int = param(1, 1, 15, unit="cells", doc="merged particles split where a non-liquid cell is at "
                             "most this far (< merge_depth: the band between is the hysteresis)")
    interval: int = param(1, 1, 1000, unit="substeps", doc="substeps from one resampling to the next")

    def __post_init__(self):
        super().__post_init__()
        if self.split_depth >= self.merge_depth:
            raise ConfigError(f"adaptive.split_depth = {self.split_depth} is out of range: valid range "
                              f"[1, adaptive.merge_depth - 1 = {self.merge_depth - 1}] cells")


@dataclass(frozen=True)
class SolverParams(Validated):
    """One FLIP/PIC liquid solver, SPEC §1; defaults are the paper's and the reference program's."""
    cfl: float = param(1.0, 0.0, 10.0, lo_open=True, unit="cells per substep",
                       doc="largest particle displacement per substep")
    flip_alpha: float = param(0.95, 0.0, 1.0, doc="FLIP fraction α of Ando Eq. 16 (0 = PIC)")
    p2g_support: float = param(1.4, 0.5, 2.0, unit="Δx", doc="sharp-kernel support of P2G (Ando Eq. 11)")
    alpha_liquid: float = param(0.2, 0.0, 1.0, lo_open=True,
                                doc="α_L: liquid-cell mass threshold as a fraction of a full cell (Eq. 15); a "
                                "cell whose density level set reads ρ ≥ ½ is liquid too (grid._classify)")
    gravity: float = param(9.81, 0.0, 1000.0, unit="m/s²", doc="gravity magnitude along -y")
    jitter: float = param(0.0, 0.0, 0.5, unit="d0", doc="random offset of seeded and emitted particles "
                          "(per axis, drawn from --seed)")
    extrapolation_layers: int = param(4, 1, 32, unit="cells", doc="velocity extrapolation depth into air")
    advection: str = param("trapezoid", choices=("trapezoid", "leapfrog"),
                           doc="time integration of the particles (advect.py): trapezoid moves them with "
                           "½(u_old + u_new) (free fall exact; adds energy to waves: a sloshing tank's KE x1.25 in "
                           "1.5 periods, and packs a dense skin under the surface); leapfrog kicks the "
                           "velocity over half the last substep and half this one and moves with u_new "
                           "(free fall exact, waves keep their energy, the volume 10x steadier; a rigid "
                           "rotation loses (ω·dt)²/2 of its energy per substep), with the ghost-fluid "
                           "surface of a liquid cell reading ρ ≤ ½ at its own centre")
    transfer: str = param("flip", choices=("flip", "apic"),
                          doc="particle-grid transfer (transfer.py): flip is Eq. 16's FLIP/PIC blend; apic adds "
                          "the affine velocity of Jiang et al. 2015 (each particle carries the grid velocity's "
                          "gradient C_p from G2P and deposits v_p + C_p·(x_face − x_p) in P2G), so the PIC part "
                          "keeps a flow's linear part: rotation, a wave's strain")
    max_substeps: int = param(2000, 1, 1000000, doc="substeps per frame above which the run is a blow-up")
    max_speed: float = param(1000.0, 0.0, None, lo_open=True, unit="m/s",
                             doc="particle speed above which the run is a blow-up")
    pressure: PressureParams = field(default_factory=PressureParams)
    sheets: SheetParams = field(default_factory=SheetParams)
    correction: CorrectionParams = field(default_factory=CorrectionParams)
    viscosity: ViscosityParams = field(default_factory=ViscosityParams)
    surface_tension: SurfaceTensionParams = field(default_factory=SurfaceTensionParams)
    adaptive: AdaptiveParams = field(default_factory=AdaptiveParams)


def parse_value(key: str, text: str, like: Any) -> Any:
    """Convert `text` to the type of the default `like`; a bad literal names the key."""
    t = text.strip()
    try:
        if isinstance(like, bool):
            low = t.lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if isinstance(like, int):
            v = float(t)
            if not v.is_integer():
                raise ValueError
            return int(v)
        if isinstance(like, float):
            return float(t)
        if isinstance(like, tuple):
            return tuple(float(s) for s in t.strip("()[]").split(","))
        return t
    except ValueError:
        kind = type(like).__name__
        raise ConfigError(f"{key} = {text!r} is not a valid {kind}") from None


def _keys(obj, prefix="") -> list[str]:
    out = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        out += _keys(v, prefix + f.name + ".") if isinstance(v, Validated) else [prefix + f.name]
    return out


def solver_keys() -> list[str]:
    return _keys(SolverParams())


def apply_overrides(params: SolverParams, items: dict[str, str]) -> SolverParams:
    """Apply `--set` items (already stripped of `scene.` keys) to the solver parameters."""
    changes: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    valid = solver_keys()
    for key, text in items.items():
        if key not in valid:
            raise ConfigError(f"--set {key}: unknown key; valid keys are {', '.join(valid)} and scene.* "
                              "(see `taichi-sheets list --params`)")
        if "." in key:
            group, name = key.split(".", 1)
            sub = getattr(params, group)
            nested.setdefault(group, {})[name] = parse_value(key, text, getattr(sub, name))
        else:
            changes[key] = parse_value(key, text, getattr(params, key))
    for group, kv in nested.items():
        changes[group] = dataclasses.replace(getattr(params, group), **kv)
    return dataclasses.replace(params, **changes)


def to_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def from_dict(d: dict) -> SolverParams:
    d = dict(d)
    pr = PressureParams(**d.pop("pressure", {}))
    sh = SheetParams(**d.pop("sheets", {}))
    co = CorrectionParams(**d.pop("correction", {}))
    vi = ViscosityParams(**d.pop("viscosity", {}))
    st = SurfaceTensionParams(**d.pop("surface_tension", {}))
    return SolverParams(pressure=pr, sheets=sh, correction=co, viscosity=vi, surface_tension=st, **d)

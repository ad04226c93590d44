"""Simulation: steps a Scene frame by frame in CFL-limited substeps; `substep()` reads as SPEC §1."""
from __future__ import annotations

import contextlib
import math
import time

import numpy as np
import taichi as ti

from . import advect as advection
from . import adaptive, backend, bubbles, extrapolate, forces, stokes, surface_tension, transfer, viscosity
from .anisotropy import Anisotropy
from .config import SolverParams
from .correction import Correction
from .emitters import NozzleSource
from .errors import ConfigError, SimulationError
from .grid import Grid, classify
from .neighbors import CellSort
from .particles import ATTRS, DEAD, EMITTED, LIQUID_SHIFT, Particles
from .pressure import PressureSolver
from .scene import Scene
from .sheets import Sheets
from .shapes import union_sdf

STAGES = ("emit", "sort", "adaptive", "anisotropy", "sheets", "correction", "resort", "p2g", "classify", "forces", "viscosity",
          "tension", "pressure", "density", "extrapolate", "g2p", "advect")


def grid_resolution(size, res: int) -> tuple[float, tuple[int, ...]]:
    """Δx = longest side / res; every side rounds to whole cells (SPEC §7: `--res` is cells across
    the longest side)."""
    if not isinstance(res, (int, np.integer)) or isinstance(res, bool) or res < 8 or res > 2048:
        raise ConfigError(f"res = {res!r} is out of range: valid range [8, 2048] cells across the longest side")
    dx = max(size) / res
    cells = tuple(max(4, int(round(s / dx))) for s in size)
    return dx, cells


def seed_particles(scene: Scene, dx: float, cells, jitter: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lattice points at spacing d0 = Δx/2 (2^d per cell) inside a liquid and outside solids; their
    velocities and flags (the liquid's viscosity index, particles.LIQUID_SHIFT)."""
    dim, d0 = scene.dim, 0.5 * dx
    n = [2 * c for c in cells]
    xs, vs, fs, amps = [], [], [], []
    axes = [(np.arange(k) + 0.5) * d0 for k in n]
    for i0 in range(0, n[0], 64):  # slabs keep memory small on big grids
        sub = [axes[0][i0:i0 + 64]] + axes[1:]
        pts = np.stack(np.meshgrid(*sub, indexing="ij"), -1).reshape(-1, dim)
        if scene.solids:
            pts = pts[union_sdf([s.shape for s in scene.solids], pts) > 0]
        taken = np.zeros(len(pts), bool)
        for body in scene.liquids:
            inside = (body.shape.sdf(pts) < 0) & ~taken
            taken |= inside
            if inside.any():
                xs.append(pts[inside])
                vs.append(np.broadcast_to(np.asarray(body.velocity, float)[:dim], (int(inside.sum()), dim)))
                fs.append(np.full(int(inside.sum()), scene.viscosity_index(body) << LIQUID_SHIFT, np.int32))
                amps.append(np.full(int(inside.sum()), jitter if body.jitter is None else float(body.jitter)))
    if not xs:
        return np.zeros((0, dim)), np.zeros((0, dim)), np.zeros(0, np.int32)
    x, v, f = np.concatenate(xs), np.concatenate(vs), np.concatenate(fs)
    amp = np.concatenate(amps)
    if np.all(amp == jitter):  # one draw as before LiquidBody.jitter existed: such runs stay bit-identical
        if jitter > 0:
            x = x + rng.uniform(-jitter * d0, jitter * d0, size=x.shape)
    elif amp.max() > 0:  # bodies with their own jitter (LiquidBody.jitter)
        x = x + rng.uniform(-1.0, 1.0, size=x.shape) * (amp * d0)[:, None]
    return x, v, f


class Simulation:
    def __init__(self, scene: Scene, params: SolverParams = SolverParams(), res: int | None = None,
                 seed: int = 0):
        if backend.current() is None:
            backend.init("cpu")
        scene.validate()
        self.scene, self.params, self.seed = scene, params, int(seed)
        self.dim = scene.dim
        self.res = int(res if res is not None else scene.res)
        self.dx, self.cells = grid_resolution(tuple(scene.size), self.res)
        self.d0 = 0.5 * self.dx
        self.rng = np.random.default_rng(self.seed)
        self.grid = Grid(self.dim, self.cells, self.dx, scene.solids)
        x, v, fl = seed_particles(scene, self.dx, self.cells, params.jitter, self.rng)
        if scene.liquids and len(x) == 0:
            raise ConfigError(f"scene {scene.name!r}: no liquid lies inside the open domain at res {self.res} "
                              f"(Δx = {self.dx:.4g} m); enlarge the liquid or raise --res")
        self.p = Particles(self.dim, capacity=max(1024, int(1.25 * len(x))))
        self.p.affine = self.params.transfer == "apic"
        self.p.add(x, v, flags=fl)
        self._initial_mass = float(len(x))  # full-particle units; emission adds to it
        self.bubbles = bubbles.BubbleSet(scene, params.gravity)      # SPEC §12: massless, carried
        for xb, _ in self.bubbles.positions(scene, self.rng):
            self.p.add(xb, np.zeros_like(xb), m=0.0, flags=bubbles.BUBBLE)
        self.cells_sort = CellSort(self.dim, self.cells, self.dx)
        self.adaptive = None
        if params.adaptive.enabled:                                  # SPEC §3, Ando Alg. 2
            self.adaptive = adaptive.Adaptive(self.grid, params.adaptive, self.seed)
            self.p.level_max = max(self.p.level_max, self.adaptive.lmax)  # kernels compile for merged ones
        self.atomic = backend.uses_atomics()
        self.pressure = PressureSolver(self.grid, params.pressure, self.atomic)
        if params.advection == "leapfrog":  # the surface of a thin liquid cell at its centre (pressure._theta)
            self.pressure.theta_thin = params.pressure.theta_min
        self.sources = [NozzleSource(e, self.d0, params.jitter, self.seed, i) for i, e in enumerate(scene.emitters)]
        self.anisotropy = Anisotropy(self.dim, self.grid, params.sheets)          # Eq. 12, 17–20
        self.sheets = Sheets(self.dim, self.grid, params.sheets, self.anisotropy, self.seed)  # Alg. 1, Eq. 24
        mat = scene.material
        self.mus = scene.viscosities()                               # per liquid (particle flags' index)
        self.viscous, self.viscosity_reason = viscosity.needed(
            params.viscosity, max(self.mus) / mat.density, self.dx, scene.frames / scene.fps)
        self.viscosity = None
        if self.viscous:                                             # SPEC §11, only where it matters
            self.viscosity = viscosity.ViscositySolver(self.grid, params.viscosity, self.atomic)
            self.viscosity.set_viscosity(mat.viscosity if len(self.mus) == 1 else self.mus)
        self.correction = Correction(self.dim, self.grid, params.correction, mat.density,
                                     min(self.mus) if self.viscosity is not None else 0.0)
        self.stokes = None
        if self.viscosity is not None and params.viscosity.coupling == "stokes":
            self.stokes = stokes.StokesSolver(self.grid, self.viscosity, self.pressure)
        self.tension = None
        self.tension_on, self.tension_reason = surface_tension.needed(
            params.surface_tension, mat.density, mat.surface_tension, params.gravity, self.dx)
        if self.tension_on:                                          # SPEC §10, only where it matters
            self.tension = surface_tension.SurfaceTension(self.grid, params.surface_tension, mat.density,
                                                          mat.surface_tension,
                                                          mat.viscosity if self.viscosity is not None else 0.0)
        self._dt_by = "cfl"
        self._frame_dt_by = {}  # which limit set each substep of the current frame (stats)
        self._frame_vc = {}     # substeps per volume-controller state in the current frame (stats)
        self._frame_visc = dict(visc_iters=0, visc_residual=0.0, visc_unconverged=0)
        self._frame_density = []  # per substep: the density correction's iterations and max over-density
        self._held_on = False  # nozzles hold their mouth's faces in the viscous solve while they pour
        self.t = 0.0
        self.frame = 0
        self.profile = False
        self.timers = {s: 0.0 for s in STAGES}
        self.counters = dict(substeps=0, emitted=0, bubbles_left=0, bubbles_entrained=0)
        self._frame_counts = dict(n_inserted=0, n_removed=0, n_merged=0, n_split=0)
        self._dead = 0  # particles flagged DEAD since the last sort (still in the arrays, no mass)
        self._dt_prev = 0.0  # the last substep's dt: the leapfrog kick spans half of it
        self._frame_cfl = 0.0
        self._speed = self.p.speed_stats()[0]
        self._check_state()

    # -- units -----------------------------------------------------------------------------------
    @property
    def particle_mass_kg(self) -> float:
        """Physical mass of one full particle: ρ·d0^d (kg; per metre of depth in 2D)."""
        return self.scene.material.density * self.d0 ** self.dim

    # -- stepping --------------------------------------------------------------------------------
    def dt_limit(self) -> float:
        """SPEC §1: CFL·Δx/max|u|, the gravity limit 0.5·√(Δx/g) and, with surface tension, the
        capillary limit √(ρΔx³/(2πσ)) (§10); `_dt_by` names the one that set dt."""
        prm = self.params
        speed = max(self._speed, max((s.speed for s in self.sources), default=0.0))
        lims = {"cfl": prm.cfl * self.dx / speed if speed > 0 else math.inf}
        if prm.gravity > 0:
            lims["gravity"] = 0.5 * math.sqrt(self.dx / prm.gravity)
        if self.tension is not None:
            lims["capillary"] = self.tension.dt_limit()
        self._dt_by = min(lims, key=lims.get)
        return lims[self._dt_by]

    def step(self, frame_dt: float) -> dict:
        """Advance by frame_dt seconds in substeps that end exactly on the frame boundary."""
        if not (frame_dt > 0 and math.isfinite(frame_dt)):
            raise ConfigError(f"frame_dt = {frame_dt} is out of range: valid range (0, inf) s")
        t_end = self.t + frame_dt
        n_sub, iters, self._frame_cfl = 0, 0, 0.0
        self._frame_visc = dict(visc_iters=0, visc_residual=0.0, visc_unconverged=0)
        self._frame_dt_by, self._frame_vc, self._frame_density = {}, {}, []
        wall = time.perf_counter()
        while self.t < t_end - 1e-12 * max(1.0, t_end):
            remain = t_end - self.t
            dt = self.dt_limit()
            by = self._dt_by
            if remain <= dt:
                dt, by = remain, "frame"
            elif remain < 2 * dt:
                dt, by = 0.5 * remain, "frame"  # avoid a sliver of a last substep
            self._frame_dt_by[by] = self._frame_dt_by.get(by, 0) + 1
            self.substep(dt)
            vc = self.pressure.last.get("volume_control", "off")
            self._frame_vc[vc] = self._frame_vc.get(vc, 0) + 1
            n_sub += 1
            iters += self.pressure.last["iters"]
            if self.viscosity is not None:
                fv, lv = self._frame_visc, self.viscosity.last
                fv["visc_iters"] += lv["iters"]
                fv["visc_residual"] = max(fv["visc_residual"], lv["residual"])
                fv["visc_unconverged"] += 0 if lv["converged"] else 1
            if n_sub > self.params.max_substeps:
                hint = (f"each frame is {frame_dt:.3g} s and dt is {dt:.3g} s (set by the {by} limit): raise --fps "
                        "(shorter frames) or --set max_substeps=N")
                if by == "cfl":  # the speed sets dt: it may be a real blow-up
                    hint += "; if max speed is far above the scene's, the flow is unstable: lower cfl"
                raise SimulationError(
                    f"at t = {self.t:.4g} s: more than max_substeps = {self.params.max_substeps} substeps in one "
                    f"frame (max speed {self._speed:.3g} m/s). Hint: {hint}")
        self.t = t_end
        self.frame += 1
        self._drop_dead()
        return self.frame_stats(n_sub, iters, time.perf_counter() - wall)

    @contextlib.contextmanager
    def _stage(self, name):
        if not self.profile:
            yield
            return
        ti.sync()
        t0 = time.perf_counter()
        yield
        ti.sync()
        self.timers[name] += time.perf_counter() - t0

    def substep(self, dt: float) -> None:
        p, g, prm = self.p, self.grid, self.params
        self.last_dt = dt
        # leapfrog (advect.py): forces kick the velocity over half the last substep and half this one,
        # positions drift over this one; the first kick of a run is half a substep (v(0) → v(dt/2)).
        # Free fall is then exact for any sequence of substeps, and an oscillation keeps its energy.
        kick = 0.5 * (self._dt_prev + dt) if prm.advection == "leapfrog" else dt
        self._dt_prev = dt
        with self._stage("emit"):
            self._emit(dt)
            self._hold_nozzles()
        if p.n == 0:
            self.t += dt
            self._dt_prev = 0.0  # the first particles start with a half kick
            return
        with self._stage("sort"):
            self.cells_sort.sort(p, dead=self._dead)                   # §1.1 counting sort, shared
            self._dead = 0                                             # (drops last substep's removals)
        if self.adaptive is not None:
            with self._stage("adaptive"):                              # Alg. 2: merge deep, split near air
                merged, split = self.adaptive.resample(p, self.cells_sort)
                if merged or split:
                    self.cells_sort.sort(p, dead=merged)               # drops the merged-away, bins the children
                self._frame_counts["n_merged"] += merged
                self._frame_counts["n_split"] += split
        self._preserve_sheets(dt)                                      # Eq. 12, 17–24, §5.2
        with self._stage("p2g"):                                       # Eq. 11 (+ Eq. 15 mass)
            if self.cells_sort.reach() > 1:                            # moved past P2G's one-cell slab margin
                self.cells_sort.sort(p, dead=self._dead)               # (radii above Δx: ℓ_max > 8 in 3D)
                self._dead = 0
            transfer.p2g(p, self.cells_sort, g, prm.p2g_support, self.atomic, level_max=p.level_max,
                         affine=p.affine)
        with self._stage("classify"):
            classify(g, prm.alpha_liquid)                              # Eq. 15
            if self.adaptive is not None:
                self.adaptive.fill_deep(p)                             # merged particles' lumps out of ρ
        with self._stage("extrapolate"):
            extrapolate.extrapolate(g, 2)                              # defined Δu near the surface
            g.u_old.copy_from(g.u)
        with self._stage("forces"):
            forces.apply(g, prm.gravity, kick)                         # gravity
        if self.tension is not None:
            with self._stage("tension"):                               # §10: p_liquid = σκ at the surface
                self.tension.apply(self.pressure, kick)
        if self.pressure.V0 is None:
            self.pressure.V0 = self.pressure.volume()
        split = self.viscosity is not None and self.viscosity.active
        if split and self.viscosity.table is not None:
            with self._stage("viscosity"):
                self.viscosity.from_particles(p)                       # per-liquid μ onto the cells
        if split and self.stokes is not None:
            with self._stage("viscosity"):                             # one coupled solve (stokes.py)
                self.stokes.solve(kick, self.scene.material.density, self.pressure._volume_target(dt))
        elif split:
            with self._stage("pressure"):                              # viscosity acts on a projected u, so
                self.pressure.project(dt, control=False)               # it cannot shear the hydrostatic part
            with self._stage("viscosity"):                             # of u* (a tank at rest stays so)
                self.viscosity.solve(kick, self.scene.material.density)  # implicit 2μD(u), Batty & Bridson
        if self.stokes is None or not split:
            with self._stage("pressure"):                              # ghost fluid, solids, PI volume; the
                self.pressure.project(dt, tension=not split)           # jump once per substep
        shift = prm.pressure.density_correction > 0
        if shift:
            with self._stage("density"):                               # crowded cells give particles away
                if self.stokes is not None and split:                  # (the projection's matrix; the
                    self.pressure.assemble(dt, 0.0, 0.0)               # coupled solve builds none)
                self._frame_density.append(self.pressure.density_displacement(
                    prm.pressure.density_correction, g.uw))            # g.uw: P2G's weights, free now
        with self._stage("extrapolate"):
            extrapolate.extrapolate(g, prm.extrapolation_layers)       # §1.10
        with self._stage("g2p"):
            transfer.g2p(p, g, prm.flip_alpha,                         # Eq. 16 (PIC-er at a tense surface)
                         prm.surface_tension.flip_alpha_surface if self.tension is not None else None,
                         affine=p.affine)
        with self._stage("advect"):
            self.cells_sort.stale("the density shift and advection")   # the next substep sorts again
            if shift:
                advection.shift(p, g, g.uw)
            advection.advect(p, g, dt, prm.advection)                  # RK2, push out of solids
            left = self.bubbles.rise(p, g, dt)                         # §12: slip up, leave at the surface
            self._dead += left
            self.counters["bubbles_left"] += left
            self.counters["bubbles_entrained"] += self.bubbles.entrain_at_folds(p, g, dt, self.counters["substeps"])
        s0 = self._speed
        self._speed, bad = p.speed_stats()
        self.t += dt
        self.counters["substeps"] += 1
        self._frame_cfl = max(self._frame_cfl, max(s0, self._speed) * dt / self.dx)
        if bad or self._speed > prm.max_speed:
            what = f"{bad} particle velocities are NaN or infinite" if bad else \
                f"max particle speed {self._speed:.3g} m/s exceeds max_speed = {prm.max_speed:g} m/s"
            raise SimulationError(f"blow-up at t = {self.t:.4g} s: {what}. Hint: lower cfl (now {prm.cfl:g}, "
                                  "--set cfl=0.5), raise pressure.max_iters, or check the scene's inputs")

    def _preserve_sheets(self, dt: float) -> None:
        """SPEC §1.3–1.5 and §1.13 on one sorted snapshot: density and anisotropy, removal (Eq. 24),
        insertion candidates (Alg. 1), the position correction (§4), then the new particles; one
        more sort drops the removed and bins the moved and the new."""
        p, sh, prm = self.p, self.sheets, self.params
        if not (prm.sheets.enabled or prm.correction.enabled):
            return
        with self._stage("anisotropy"):
            self.anisotropy.analyse(p, self.cells_sort)                # Eq. 12, 17–20
        removed = inserted = 0
        if prm.sheets.enabled:
            with self._stage("sheets"):
                removed = sh.remove(p)                                 # Eq. 24, mass to a neighbour
                sh.select(p, self.cells_sort)                          # Alg. 1, Eq. 21–23
        if prm.correction.enabled:
            with self._stage("correction"):
                self.correction.apply(p, self.cells_sort, self.anisotropy.nrm, dt,  # §4 springs,
                                      self._speed)                          # re-sampling
        if prm.sheets.enabled:
            with self._stage("sheets"):
                inserted = sh.append(p)
        sh.steps += 1
        self._frame_counts["n_inserted"] += inserted
        self._frame_counts["n_removed"] += removed
        # no second sort: P2G takes the moved particles in wider slabs and the appended ones after
        # them; the removed ones (DEAD, no mass) wait for the next sort (or `_drop_dead`)
        self._dead += removed

    def _drop_dead(self) -> None:
        """Compact the particles removed since the last sort out of the arrays (at a frame's end,
        so what a frame reports and writes holds live particles only)."""
        if self._dead:
            with self._stage("resort"):
                self.cells_sort.sort(self.p, dead=self._dead)
            self._dead = 0

    def _emit(self, dt: float) -> None:
        for src in self.sources:
            out = src.emit(self.t, dt)
            if out is not None:
                x, v = out
                ok = np.all((x > 0) & (x < self.grid.size), axis=1)
                x = x[ok]
                self.p.add(x, v, flags=EMITTED | (self.scene.viscosity_index(src.nozzle) << LIQUID_SHIFT))
                self.counters["emitted"] += len(x)
                if self.pressure.V0 is not None:
                    self.pressure.V0 += len(x) * self.d0 ** self.dim  # the controller's target grows

    def _hold_nozzles(self) -> None:
        """Viscous streams hang from their nozzle (see NozzleSource.hold_particles)."""
        if self.viscosity is None or not self.sources:
            return
        on = [s for s in self.sources if s.active(self.t)]
        for s in on:
            s.hold_particles(self.p, self.dx, self.t)
        pulsed = any(s.nozzle.pulse_hz > 0 for s in on)  # the held values follow the beat
        if bool(on) != self._held_on or (on and self.viscosity.n_held == 0) or pulsed:
            if on:
                parts = [s.held_faces(self.grid, self.t) for s in on]
                self.viscosity.set_hold(np.concatenate([i for i, _ in parts]), np.concatenate([v for _, v in parts]))
            else:
                self.viscosity.set_hold()
            self._held_on = bool(on)

    def _check_state(self):
        s, bad = self.p.speed_stats()
        if bad:
            raise ConfigError(f"{bad} initial particle velocities are not finite")

    # -- reporting -------------------------------------------------------------------------------
    def frame_stats(self, substeps=0, iters=0, wall_s=0.0) -> dict:
        return {
            "frame": self.frame, "time": self.t, "wall_s": wall_s, "substeps": substeps,
            "n_particles": self.p.n, "mass": self.p.total_mass() * self.particle_mass_kg,
            "volume": self.pressure.last.get("volume", 0.0), "max_speed": self._speed,
            "max_cfl": self._frame_cfl, "cg_iters": iters,
            "cg_residual": self.pressure.last.get("residual", 0.0), "n_emitted": self.counters["emitted"],
            "n_thin": self.anisotropy.n_thin() if self.p.n and (self.params.sheets.enabled or
                                                           self.params.correction.enabled) else 0,
            **self._take_frame_counts(),
            **({"n_per_level": self.adaptive.level_counts(self.p)} if self.adaptive is not None else {}),
            **({"n_bubbles": self.n_bubbles(), "n_bubbles_left": self.counters["bubbles_left"],
                  "n_bubbles_entrained": self.counters["bubbles_entrained"]}
               if self.bubbles.specs else {}),
            "dt_limit": max(self._frame_dt_by, key=self._frame_dt_by.get) if self._frame_dt_by else "none",
            "dt_limits": dict(self._frame_dt_by),
            "volume_control": dict(self._frame_vc),
            **({"density_iters": sum(d["density_iters"] for d in self._frame_density),
                "density_excess": max(d["density_excess"] for d in self._frame_density)}
               if self._frame_density else {}),
            **(self._frame_visc if self.viscous else {}),
        }

    def n_bubbles(self) -> int:
        fl = self.p.flags.to_numpy()[: self.p.n]
        return int(np.count_nonzero(((fl & bubbles.BUBBLE) != 0) & ((fl & DEAD) == 0)))

    def _take_frame_counts(self) -> dict:
        out = dict(self._frame_counts)
        self._frame_counts = dict(n_inserted=0, n_removed=0, n_merged=0, n_split=0)
        return out

    def particles_numpy(self) -> dict:
        self._drop_dead()
        return self.p.numpy()

    # -- checkpoints -----------------------------------------------------------------------------
    def state(self) -> dict:
        self._drop_dead()
        d = {f"p_{k}": v for k, v in self.p.numpy().items()}
        d.update(t=np.float64(self.t), frame=np.int64(self.frame), speed=np.float64(self._speed),
                 V0=np.float64(self.pressure.V0 if self.pressure.V0 is not None else np.nan),
                 y=np.float64(self.pressure.y), phases=np.array([s.phase for s in self.sources], float),
                 layers=np.array([s.layers for s in self.sources], np.int64),
                 emitted=np.int64(self.counters["emitted"]), sheet_steps=np.int64(self.sheets.steps),
                 substeps=np.int64(self.counters["substeps"]), dt_prev=np.float64(self._dt_prev),
                 bubbles_entrained=np.int64(self.counters["bubbles_entrained"]),
                 bubbles_left=np.int64(self.counters["bubbles_left"]))
        if self.adaptive is not None:  # its zones come from the last classification
            d.update(adaptive_ctype=self.grid.ctype.to_numpy(), adaptive_steps=np.int64(self.adaptive.steps))
        if self.viscosity is not None:  # the viscous solve's warm start: a resumed run is the same run
            d.update(visc_prev=self.viscosity._prev.to_numpy(), visc_prev_dt=np.float64(self.viscosity._prev_dt))
        if self.stokes is not None and self.stokes.method == "minres":  # the coupled solve's warm start
            d.update(stokes_prev=self.stokes._prev.to_numpy(), stokes_prev_dt=np.float64(self.stokes._prev_dt))
        return d

    def load_state(self, d) -> None:
        self.p.load({k: d[f"p_{k}"] for k in ATTRS if f"p_{k}" in d})
        if self.adaptive is not None:
            self.p.level_max = max(self.p.level_max, self.adaptive.lmax)
            if "adaptive_ctype" in d:
                self.grid.ctype.from_numpy(np.asarray(d["adaptive_ctype"], np.int32))
                self.adaptive.steps = int(d["adaptive_steps"])
        self.t, self.frame, self._speed = float(d["t"]), int(d["frame"]), float(d["speed"])
        v0 = float(d["V0"])
        self.pressure.V0 = None if math.isnan(v0) else v0
        self.pressure.y = float(d["y"])
        for s, ph in zip(self.sources, d["phases"]):
            s.phase = float(ph)
        for s, n in zip(self.sources, d["layers"] if "layers" in d else []):
            s.layers = int(n)
        self.counters["emitted"] = int(d["emitted"])
        self.sheets.steps = int(d["sheet_steps"]) if "sheet_steps" in d else 0
        for k in ("substeps", "bubbles_entrained", "bubbles_left"):
            if k in d:
                self.counters[k] = int(d[k])
        self._dt_prev = float(d["dt_prev"]) if "dt_prev" in d else 0.0
        if self.viscosity is not None and "visc_prev" in d and len(d["visc_prev"]) == self.viscosity.n:
            self.viscosity._prev.from_numpy(np.asarray(d["visc_prev"], np.float64))
            self.viscosity._prev_dt = float(d["visc_prev_dt"])
        st = self.stokes
        if st is not None and st.method == "minres" and "stokes_prev" in d and len(d["stokes_prev"]) == st._prev.shape[0]:
            st._prev.from_numpy(np.asarray(d["stokes_prev"], np.float64))
            st._prev_dt = float(d["stokes_prev_dt"])
        self._dead = 0

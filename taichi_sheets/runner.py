"""Running a scene into an output folder (SPEC §7), frame by frame, resumable after a kill."""
from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__, backend, surface_tension, viscosity
from .adaptive import unit_points
from . import io as cache
from .config import SolverParams, apply_overrides, check_value, parse_value, to_dict
from .bubbles import BUBBLE
from .errors import ConfigError
from .scenes import load_scene

CHECKPOINT = "checkpoint.npz"


@dataclass
class RunSettings:
    scene: str
    out: str = ""
    frames: int | None = None
    fps: float | None = None
    res: int | None = None
    dim: int | None = None
    arch: str = "cpu"
    sets: dict = field(default_factory=dict)
    render: bool = True
    mesh: bool = True
    width: int = 480
    height: int = 270
    spp: int = 2
    preview: bool = False
    seed: int | None = None  # None: 0 for a new run, the recorded seed on --resume
    resume: bool = False
    overwrite: bool = False
    progress: bool = True
    view: object = None     # render.camera.View (default: the three-quarter preset framing the domain)
    tank: str = "auto"      # the domain's side walls in pictures: auto (the scene's), none, matte, glass

    def validate(self):
        from .pictures import check_tank
        check_tank(self.tank)
        if self.frames is not None:
            check_value("--frames", self.frames, dict(lo=1, hi=1_000_000))
        if self.fps is not None:
            check_value("--fps", self.fps, dict(lo=0.0, hi=100_000.0, lo_open=True, unit="frames/s"))
        if self.res is not None:
            check_value("--res", self.res, dict(lo=8, hi=2048, unit="cells across the longest side"))
        if self.dim is not None and self.dim not in (2, 3):
            raise ConfigError(f"--dim {self.dim} is not valid: one of 2, 3")
        if self.seed is not None:
            check_value("--seed", self.seed, dict(lo=0, hi=2 ** 31 - 1))


def split_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ConfigError(f"--set {it!r} is not KEY=VALUE")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def override_material(mat, items: dict[str, str]):
    """`--set material.density=1200` etc.; `--set material.name=honey` picks a preset first."""
    from .materials import PRESETS
    if "name" in items:
        if items["name"] not in PRESETS:
            raise ConfigError(f"material.name = {items['name']!r} is not valid: one of {', '.join(PRESETS)}")
        mat = PRESETS[items["name"]]
    kv = {}
    for k, text in items.items():
        if k == "name":
            continue
        if k not in ("density", "viscosity", "surface_tension"):
            raise ConfigError(f"--set material.{k}: unknown key; valid are material.name, material.density, "
                              "material.viscosity, material.surface_tension")
        kv[k] = parse_value(f"material.{k}", text, getattr(mat, k))
    return dataclasses.replace(mat, **kv) if kv else mat


# what a run folder holds (`--overwrite` removes exactly these, nothing else the user keeps there)
RUN_FILES = ("scene.json", "stats.jsonl", CHECKPOINT, "render.mp4")
RUN_GLOBS = ("particles/*.ply", "render/*.png", "mesh/*.ply", "mesh/*.obj", "turntable/*.png")


def _claim_folder(out: Path, overwrite: bool) -> None:
    """A new run never writes into another run's folder: its frames would mix with the old ones
    (a 12-frame run over a 48-frame one leaves frames 13-48 behind)."""
    old = [f for f in RUN_FILES if (out / f).exists()] + [g for g in RUN_GLOBS if any(out.glob(g))]
    if not old:
        return
    if not overwrite:
        what = "a run"
        try:
            r = cache.read_json(out / "scene.json")["run"]
            n = len(list(out.glob("particles/*.ply")))
            what = f"a run of {r['scene']!r} ({n} of {r['frames']} frames)"
        except Exception:  # noqa: BLE001 - only the message's detail depends on it
            pass
        raise ConfigError(f"--out {str(out)!r} already holds {what}: add --resume to continue it, "
                          "--overwrite to replace it, or name another --out")
    for f in RUN_FILES:
        (out / f).unlink(missing_ok=True)
    for g in RUN_GLOBS:
        for f in out.glob(g):
            f.unlink()


def _adopt_recorded(s: RunSettings, meta: dict, where: Path) -> None:
    """--resume continues the recorded run: settings given again must match it (a different --res or
    --set would silently be ignored otherwise); --frames may extend it."""
    try:
        r = meta["run"]
        rec = dict(scene=r["scene"], dim=r["dim"], res=r["res"], seed=r["seed"], sets=r["sets"], fps=r["fps"])
    except (KeyError, TypeError) as e:
        raise ConfigError(f"--resume: {str(where)!r} is not a taichi-sheets run record (missing {e})") from None
    given = dict(dim=s.dim, res=s.res, seed=s.seed, fps=s.fps, sets=s.sets or None)
    diff = [f"--{k} {v!r} (recorded {rec[k]!r})" for k, v in given.items() if v is not None and v != rec[k]]
    if s.scene and s.scene != rec["scene"] and Path(s.scene).resolve() != Path(rec["scene"]).resolve():
        diff.insert(0, f"scene {s.scene!r} (recorded {rec['scene']!r})")
    if diff:
        raise ConfigError(f"--resume: {', '.join(diff)} differ from the run in {str(where.parent)!r}; "
                          "resume with the recorded settings, or start a new run (another --out or --overwrite)")
    s.scene, s.dim, s.res, s.seed, s.sets, s.fps = (rec[k] for k in ("scene", "dim", "res", "seed", "sets", "fps"))
    s.frames = r["frames"] if s.frames is None else s.frames
    s.render, s.mesh = r.get("render", s.render), r.get("mesh", s.mesh)


def _progress(enabled: bool, total: int, done: int):
    if not enabled or not sys.stderr.isatty():
        return None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    prog = Progress(TextColumn("frame {task.completed}/{task.total}"), BarColumn(),
                    TextColumn("{task.fields[sps]:.1f} substeps/s"), TimeRemainingColumn(), transient=False)
    prog.start()
    prog.add_task("run", total=total, completed=done, sps=0.0)
    return prog


def run(s: RunSettings) -> Path:
    """Simulate into s.out; return the folder. Raises ConfigError / SimulationError."""
    s.validate()
    out = Path(s.out or f"out/{Path(s.scene).stem}")
    meta_path = out / "scene.json"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file, not a folder: name a folder (it is created if missing)")
    if s.resume:
        if not meta_path.exists():
            raise ConfigError(f"--resume: {str(out)!r} holds no scene.json to resume from")
        _adopt_recorded(s, cache.read_json(meta_path), meta_path)
    else:
        _claim_folder(out, s.overwrite)
    if s.seed is None:
        s.seed = 0
    sets = dict(s.sets)
    scene_sets = {k[len("scene."):]: v for k, v in sets.items() if k.startswith("scene.")}
    mat_sets = {k[len("material."):]: v for k, v in sets.items() if k.startswith("material.")}
    solver_sets = {k: v for k, v in sets.items() if not k.startswith(("scene.", "material."))}
    scene = load_scene(s.scene, s.dim, scene_sets)
    if not scene.liquids and not scene.emitters:
        raise ConfigError(f"scene {scene.name!r} has no liquid and no emitter: nothing to simulate "
                          "(give it a LiquidBody or a Nozzle)")
    params = apply_overrides(SolverParams(), {**scene.solver, **solver_sets})  # the scene's defaults, then --set
    scene.material = override_material(scene.material, mat_sets)
    frames = s.frames if s.frames is not None else scene.frames
    fps = s.fps if s.fps is not None else scene.fps
    res = s.res if s.res is not None else scene.res
    arch = backend.init(s.arch)
    from .solver import Simulation  # after init: kernels compile for the chosen arch
    sim = Simulation(scene, params, res=res, seed=s.seed)

    for sub in ("particles",) + (("render",) if s.render else ()):
        try:
            (out / sub).mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"--out {str(out)!r}: cannot create {sub}/ ({e.strerror})") from None
    rows = []
    if s.resume and (out / CHECKPOINT).exists():
        state = cache.load_checkpoint(out / CHECKPOINT)
        try:
            sim.load_state(state)
        except (KeyError, ValueError) as e:
            raise ConfigError(f"checkpoint {str(out / CHECKPOINT)!r} does not fit this run ({type(e).__name__}: "
                              f"{e}); delete it to restart from frame 0") from None
        rows = [r for r in cache.read_stats(out / "stats.jsonl") if r["frame"] <= sim.frame]
    meta = {
        "version": __version__, "backend": arch, "seed": s.seed,
        "run": {"scene": s.scene, "dim": scene.dim, "res": res, "fps": fps, "frames": frames, "seed": s.seed,
                "sets": sets, "render": s.render, "mesh": s.mesh},
        "grid": {"cells": list(sim.cells), "dx_m": sim.dx, "d0_m": sim.d0},
        "solver": to_dict(params), "scene": scene.describe(),
        "physics": {"viscosity": {"enabled": sim.viscous, "why": sim.viscosity_reason,
                                  "coupling": params.viscosity.coupling if sim.viscous else None,
                                  "fourier_number": viscosity.fourier_number(
                                      scene.material.viscosity / scene.material.density, sim.dx,
                                      scene.frames / scene.fps)},
                    "surface_tension": {"enabled": sim.tension_on, "why": sim.tension_reason,
                                        "bond_number": surface_tension.bond_number(
                                            scene.material.density, scene.material.surface_tension,
                                            params.gravity, sim.dx),
                                        "capillary_dt_s": sim.tension.dt_limit() if sim.tension else
                                        surface_tension.capillary_dt(scene.material.density,
                                                                     scene.material.surface_tension, sim.dx),
                                        "grid_ohnesorge": sim.tension.grid_ohnesorge if sim.tension else None,
                                        "curvature_smoothing_passes": sim.tension.passes if sim.tension else None,
                                        "curvature_filter": (("flat" if sim.tension.flat else "box") if sim.tension
                                                             else None)}},
    }
    from .pictures import PictureSettings, Pictures, props_of, walls_of
    desc = meta["scene"]
    pics = Pictures(scene.dim, sim.dx, sim.grid.size, scene.material.name, scene.camera,
                    PictureSettings(s.width, s.height, s.spp, s.preview, tank=s.tank), walls_of(desc),
                    s.view, props=props_of(desc, sim.grid.size))
    if scene.dim == 3:
        meta["pictures"] = {"camera": pics.camera().describe(), "frames": "the domain, every frame",
                            "tank": pics.tank}
    cache.write_json(meta_path, meta)
    prog = _progress(s.progress, frames, sim.frame)
    radius = np.float32(sim.d0)
    try:
        while sim.frame < frames:
            st = sim.step(1.0 / fps)
            d = sim.particles_numpy()
            x, v = d["x"], d["v"]
            rad = radius * d["level"].astype(np.float32) ** (1.0 / scene.dim)
            bub = (d["flags"] & BUBBLE) != 0
            rad[bub] = sim.bubbles.radius
            cache.write_ply(out / "particles" / cache.frame_name(sim.frame, "ply"), x, v, rad,
                            d["m"] * np.float32(sim.particle_mass_kg), d["flags"])
            if s.render or (s.mesh and scene.dim == 3):
                liq = x[~bub] if sim.adaptive is None else \
                    unit_points(x[~bub], d["level"][~bub], sim.d0, scene.dim)  # merged: as the ℓ they stand for
                pics.frame(liq, out, sim.frame, render=s.render, mesh=s.mesh,  # the liquid's surface
                           bubbles=(x[bub], sim.bubbles.radius) if scene.dim == 3 and bub.any() else None)
            rows.append(st)
            cache.write_stats(out / "stats.jsonl", rows)
            cache.save_checkpoint(out / CHECKPOINT, sim.state())
            sps = st["substeps"] / max(st["wall_s"], 1e-9)
            if prog is not None:
                prog.update(prog.task_ids[0], completed=sim.frame, sps=sps)
            elif s.progress:
                print(f"frame {sim.frame}/{frames}  t={sim.t:.4f} s  {st['substeps']} substeps "
                      f"({sps:.1f}/s)  {st['n_particles']} particles", file=sys.stderr, flush=True)
    finally:
        if prog is not None:
            prog.stop()
    return out

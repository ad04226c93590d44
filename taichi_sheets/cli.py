"""The command line (SPEC §7). Exit 0 on success, 2 on bad input (one line naming the value and
its range), 1 on a simulation failure (with a hint)."""
from __future__ import annotations

import argparse
import sys

from .errors import ConfigError, SimulationError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        print(f"taichi-sheets: error: {message} (see `{self.prog} --help`)",
              file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="taichi-sheets", description="FLIP liquid simulator that preserves thin sheets")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    ls = sub.add_parser("list", help="name the builtin scenes")
    ls.add_argument("--params", action="store_true", help="also list every --set key with its range")
    r = sub.add_parser("run", help="simulate a scene into an output folder")
    r.add_argument("scene", help="builtin scene name or path to a scene .py file")
    r.add_argument("--out", default="", help="output folder (default out/SCENE)")
    r.add_argument("--frames", type=int)
    r.add_argument("--fps", type=float)
    r.add_argument("--res", type=int, help="cells across the longest domain side")
    r.add_argument("--dim", type=int, choices=(2, 3))
    r.add_argument("--arch", default="cpu", help="cpu | gpu | cuda | vulkan")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a solver (cfl, pressure.tol, ...) or scene (scene.a, ...) parameter")
    r.add_argument("--no-render", action="store_true", help="write no preview images")
    r.add_argument("--no-mesh", action="store_true", help="write no surface meshes")
    r.add_argument("--seed", type=int, default=None, help="random seed (default 0; --resume: the recorded one)")
    r.add_argument("--resume", action="store_true", help="continue the run in --out from its last frame")
    r.add_argument("--overwrite", action="store_true", help="replace the run that --out holds (default: refuse)")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.add_argument("--width", type=int, default=480, help="image width in pixels")
    r.add_argument("--height", type=int, default=270, help="image height in pixels")
    r.add_argument("--spp", type=int, default=2, help="samples per pixel")
    r.add_argument("--preview", action="store_true", help="render particles as shaded spheres (fast)")
    _camera_args(r, "the domain")
    rd = sub.add_parser("render", help="ray-trace a particle cache to render/NNNN.png (and meshes, turntables, video)")
    rd.add_argument("dir")
    rd.add_argument("--turntable", type=int, default=0, metavar="N", help="N views around one frame (the last)")
    rd.add_argument("--frame", type=int, default=0, help="the frame for --turntable (default: the last)")
    rd.add_argument("--width", type=int, default=640)
    rd.add_argument("--height", type=int, default=360)
    rd.add_argument("--spp", type=int, default=4, help="jittered samples per pixel")
    rd.add_argument("--preview", action="store_true", help="particles as shaded spheres instead of the surface")
    rd.add_argument("--mesh", action="store_true", help="also write mesh/NNNN.ply (3D)")
    rd.add_argument("--mesh-format", default="ply", help="ply or obj")
    rd.add_argument("--video", action="store_true", help="assemble an MP4 (needs the video extra)")
    rd.add_argument("--force", action="store_true", help="re-render images that exist")
    rd.add_argument("--arch", default="cpu")
    rd.add_argument("--workers", type=int, default=None, help="render N frames at once as Ray tasks (the `ray` extra)")
    rd.add_argument("--address", default=None, help="with --workers: a Ray cluster's address (default: local)")
    _camera_args(rd, "the liquid over every frame")
    w = sub.add_parser("wedge", help="run a scene at every combination of parameter values (Ray tasks with the "
                       "`ray` extra), then a summary table and a contact sheet")
    w.add_argument("scene", help="builtin scene name or path to a scene .py file")
    w.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2",
                   help="a parameter and its values (repeat for more axes; any key `run --set` takes)")
    w.add_argument("--res", default=None, metavar="R1,R2", help="resolutions (cells across the longest side)")
    w.add_argument("--out", default="", help="wedge folder (default out/wedge-SCENE); one run folder per variant")
    w.add_argument("--frames", type=int)
    w.add_argument("--fps", type=float)
    w.add_argument("--dim", type=int, choices=(2, 3))
    w.add_argument("--arch", default="cpu")
    w.add_argument("--no-render", action="store_true", help="write no images (the contact sheet needs them)")
    w.add_argument("--no-mesh", action="store_true", help="write no surface meshes")
    w.add_argument("--address", default=None, help="a Ray cluster's address (default: a local Ray runtime)")
    w.add_argument("--workers", type=int, default=None, help="local Ray: variants at once (default: one per core)")
    w.add_argument("--width", type=int, default=480)
    w.add_argument("--height", type=int, default=270)
    w.add_argument("--spp", type=int, default=2)
    ex = sub.add_parser("export", help="write a run's particles and meshes as one USD stage (the `usd` extra)")
    ex.add_argument("dir", help="a run folder (scene.json, particles/, mesh/)")
    ex.add_argument("--format", default="usd", help="usd (one stage: Points + Mesh, a time sample per frame)")
    ex.add_argument("--out", default="", help="the stage's file (.usd, .usda or .usdc; default DIR/SCENE.usd)")
    b = sub.add_parser("bench", help="benchmarks (JSON under benchmarks/results/ plus a table)")
    b.add_argument("what", choices=("dam-break", "breakdown", "sheets", "render", "compare", "viscosity", "tension",
                                    "adaptive", "stokes"))
    b.add_argument("--quick", action="store_true", help="fewer, coarser resolutions")
    b.add_argument("--peers", action="store_true", help="dam-break: also SPlisHSPlasH's DFSPH on the same case "
                   "(the `peers` extra)")
    b.add_argument("--res", type=int, default=64, help="breakdown, sheets, viscosity, adaptive, stokes: cells across the longest side")
    b.add_argument("--scene", default=None, help="breakdown, adaptive: drop (default), crown or honey; sheets: sheet "
                   "(default) or crown; compare: crown (default), drop, honey or dam-break (2D)")
    b.add_argument("--frames", type=int, default=20, help="sheets: frames per configuration; adaptive: frames before the timed substeps")
    b.add_argument("--rev", default="HEAD", help="compare: the git revision to run against this tree")
    b.add_argument("--substeps", type=int, default=16, help="compare: substeps per version")
    b.add_argument("--dim", type=int, default=2, choices=(2, 3), help="dam-break: 2D, or the 3D slab 0.5a deep")
    b.add_argument("--arch", default="cpu")
    b.add_argument("--out", default="benchmarks/results")
    v = sub.add_parser("validate", help="every validation case at 3+ resolutions: error against a known answer, "
                       "wall time and observed order in one report (report.md, validation.json, plots)")
    v.add_argument("--quick", action="store_true", help="the fast subset at coarser resolutions (≤ 15 min on 2 cores)")
    v.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    v.add_argument("--out", default="out/validation", help="report folder")
    v.add_argument("--arch", default="cpu")
    return p


def _camera_args(p, frames: str) -> None:
    from .render.camera import VIEWS
    p.add_argument("--camera", default="three-quarter", metavar="VIEW",
                   help=f"view preset, one camera for the whole sequence that keeps {frames} in the picture: "
                   f"{', '.join(VIEWS)}")
    p.add_argument("--camera-pos", default=None, metavar="X,Y,Z", help="your own camera position (m); with --camera-target")
    p.add_argument("--camera-target", default=None, metavar="X,Y,Z", help="the point it looks at (m)")
    p.add_argument("--fov", type=float, default=None, help="vertical field of view, degrees (default 38)")
    p.add_argument("--tank", default="auto", help="the domain's side walls: glass, matte (the far walls), none; "
                   "auto: the scene's choice")


def _view(args):
    from .render.camera import View
    return View(args.camera, args.camera_pos, args.camera_target, args.fov)


def _list(params: bool) -> None:
    from .scenes import builtin_names, _module
    for name in builtin_names():
        print(f"{name:12s} {_module(name).SUMMARY}")
    if params:
        from dataclasses import fields
        from .config import SolverParams, Validated, range_text
        print("\n--set keys (solver):")
        prm = SolverParams()
        for f in fields(prm):
            sub = getattr(prm, f.name)
            for g in (fields(sub) if isinstance(sub, Validated) else [f]):
                key = f"{f.name}.{g.name}" if g is not f else f.name
                print(f"  {key:29s} {range_text(g.metadata):28s} {g.metadata.get('doc', '')}")
        print("scene.KEY: the scene's build() arguments (see its file under demos/)")


def _render(args) -> None:
    from pathlib import Path

    from . import backend
    from . import io as cache
    from .pictures import PictureSettings, for_cache, mesh_field, read_positions, video
    settings = PictureSettings(args.width, args.height, args.spp, args.preview, args.mesh_format, args.tank)
    d = Path(args.dir)
    pics, files = for_cache(d, settings, _view(args))
    backend.init(args.arch)
    fps = float(cache.read_json(d / "scene.json")["run"].get("fps", 24.0))
    if args.turntable:
        if args.turntable < 1 or args.turntable > 3600:
            raise ConfigError(f"--turntable {args.turntable} is out of range: valid range [1, 3600] views")
        pick = files[-1] if not args.frame else files[0].parent / cache.frame_name(args.frame, files[0].suffix[1:])
        if not pick.exists():
            raise ConfigError(f"--frame {args.frame}: no such frame in {d / 'particles'} "
                              f"(valid range [1, {len(files)}])")
        meshes = pick.parent.name == "mesh"
        x = None if meshes else read_positions(pick, pics.dim)
        field = mesh_field(pick, pics.dx, pics.size) if meshes else \
            (pics.field(x) if pics.dim == 3 and not settings.preview else None)
        out = d / "turntable"
        out.mkdir(exist_ok=True)
        import imageio.v3 as iio
        import numpy as np
        for k in _progress_iter(range(args.turntable), "turntable"):
            iio.imwrite(out / cache.frame_name(k + 1, "png"),
                        pics.image(x, 2 * np.pi * k / args.turntable, field, turntable=True))
        print(f"wrote {args.turntable} views of {pick.name} to {out}")
        if args.video:
            print(f"wrote {video(out, d / 'turntable.mp4', min(args.turntable, 24))}")
        return
    if args.workers is not None and not (1 <= args.workers <= 1024):
        raise ConfigError(f"--workers {args.workers} is out of range: valid range [1, 1024]")
    ray = None
    if args.workers and args.workers > 1:
        from .wedge import ray_runtime
        ray = ray_runtime(args.address, args.workers)
        if ray is None:
            print('render: --workers needs Ray (pip install "taichi-sheets[ray]"): rendering here, one frame after '
                  'another', file=sys.stderr)
    if ray is not None:
        from .pictures import render_chunk
        names = [f.name for f in files]
        task = ray.remote(num_cpus=1)(render_chunk)
        chunks = [names[k::args.workers] for k in range(args.workers) if names[k::args.workers]]
        refs = [task.remote(str(d.resolve()), settings, pics.view, pics.box, args.arch, c, args.force, args.mesh)
                for c in chunks]
        done = sum(ray.get(refs))
    else:
        from .pictures import render_frames
        done = render_frames(d, pics, files, args.force, args.mesh, lambda fs: _progress_iter(fs, "render"))
    print(f"rendered {done} frames to {d / 'render'}" + (f", meshes to {d / 'mesh'}" if args.mesh else ""))
    if args.video:
        print(f"wrote {video(d / 'render', d / 'render.mp4', fps)}")


def _progress_iter(items, what):
    """Iterate with a progress bar on a terminal, a line per 10 % otherwise."""
    items = list(items)
    if sys.stderr.isatty():
        from rich.progress import track
        yield from track(items, description=what, transient=True)
        return
    step = max(1, len(items) // 10)
    for k, it in enumerate(items):
        if k % step == 0:
            print(f"{what}: {k}/{len(items)}", file=sys.stderr, flush=True)
        yield it


def main(argv=None) -> int:
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # name the subcommand whose --help lists the valid options
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        sub.choices[args.cmd].error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        if args.cmd == "list":
            _list(args.params)
        elif args.cmd == "run":
            from .runner import RunSettings, run, split_sets
            out = run(RunSettings(scene=args.scene, out=args.out, frames=args.frames, fps=args.fps, res=args.res,
                                  dim=args.dim, arch=args.arch, sets=split_sets(args.set),
                                  render=not args.no_render, mesh=not args.no_mesh, seed=args.seed,
                                  resume=args.resume, overwrite=args.overwrite, progress=not args.quiet, width=args.width,
                                  height=args.height, spp=args.spp, preview=args.preview, view=_view(args),
                                  tank=args.tank))
            print(f"wrote {out}")
        elif args.cmd == "render":
            _render(args)
        elif args.cmd == "wedge":
            from pathlib import Path

            from .runner import RunSettings
            from .wedge import wedge
            base = RunSettings(scene=args.scene, frames=args.frames, fps=args.fps, dim=args.dim, arch=args.arch,
                               render=not args.no_render, mesh=not args.no_mesh, width=args.width,
                               height=args.height, spp=args.spp)
            base.validate()
            wedge(base, args.set, args.res, args.out or f"out/wedge-{Path(args.scene).stem}", args.address,
                  args.workers)
        elif args.cmd == "export":
            from .export import FORMATS, export_usd
            if args.format not in FORMATS:
                raise ConfigError(f"--format {args.format!r} is not valid: one of {', '.join(FORMATS)}")
            print(f"wrote {export_usd(args.dir, args.out or None, lambda fr: _progress_iter(fr, 'export'))}")
        elif args.cmd == "bench":
            from . import bench
            bench.main(args)
        elif args.cmd == "validate":
            from . import backend, validate
            args.arch = backend.init(args.arch)
            validate.main(args)
        return 0
    except ConfigError as e:
        print(f"taichi-sheets: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"taichi-sheets: simulation failed: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

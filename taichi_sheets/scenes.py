"""Finding a scene: a builtin name (`taichi_sheets.demos`) or a path to a Python file whose
`build(**params) -> Scene` makes it; `scene.KEY=VALUE` overrides reach build()'s keyword arguments."""
from __future__ import annotations

import importlib.util
import inspect
from pathlib import Path

from .config import parse_value
from .errors import ConfigError
from .scene import Scene


def builtin_names() -> list[str]:
    from .demos import BUILTIN
    return list(BUILTIN)


def _module(spec: str):
    from .demos import BUILTIN, module
    if spec in BUILTIN:
        return module(spec)
    p = Path(spec)
    if p.suffix == ".py" and p.is_file():
        ms = importlib.util.spec_from_file_location(f"taichi_sheets_scene_{p.stem}", p)
        mod = importlib.util.module_from_spec(ms)
        try:
            ms.loader.exec_module(mod)
        except Exception as e:
            raise ConfigError(f"scene file {spec!r} failed to load ({type(e).__name__}: {e})") from None
        if not callable(getattr(mod, "build", None)):
            raise ConfigError(f"scene file {spec!r} defines no build() function")
        return mod
    raise ConfigError(f"unknown scene {spec!r}: valid are {', '.join(BUILTIN)} or a path to a .py scene file")


def scene_params(spec: str) -> dict:
    """build()'s keyword arguments and defaults (except dim)."""
    sig = inspect.signature(_module(spec).build)
    return {k: p.default for k, p in sig.parameters.items()
            if k != "dim" and p.default is not inspect.Parameter.empty}


def load_scene(spec: str, dim: int | None = None, overrides: dict[str, str] | None = None) -> Scene:
    mod = _module(spec)
    defaults = scene_params(spec)
    kwargs = {}
    for key, text in (overrides or {}).items():
        if key not in defaults:
            raise ConfigError(f"--set scene.{key}: unknown scene parameter; valid for {spec!r}: "
                              + ", ".join(f"scene.{k}" for k in defaults))
        kwargs[key] = parse_value(f"scene.{key}", text, defaults[key])
    if dim is not None:
        if "dim" not in inspect.signature(mod.build).parameters:
            raise ConfigError(f"--dim: scene {spec!r} has a fixed dimension")
        kwargs["dim"] = dim
    given = ", ".join(f"scene.{k}={v}" for k, v in (overrides or {}).items())
    where = f"scene {spec!r}" + (f" with {given}" if given else "")
    try:
        scene = mod.build(**kwargs)
    except (TypeError, ValueError) as e:  # ConfigError included: say which inputs made the scene
        raise ConfigError(f"{where}: {e}") from None
    except Exception as e:  # noqa: BLE001 - a user's build() may raise anything: one line, exit 2
        tb = e.__traceback__
        while tb.tb_next is not None:
            tb = tb.tb_next
        at = f" at {Path(tb.tb_frame.f_code.co_filename).name}:{tb.tb_lineno}"
        raise ConfigError(f"{where}: build() raised {type(e).__name__}: {e}{at}") from None
    if not isinstance(scene, Scene):
        raise ConfigError(f"scene {spec!r}: build() returned {type(scene).__name__}, not a Scene")
    scene.validate()
    return scene

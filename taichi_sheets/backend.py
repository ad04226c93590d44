"""Taichi start-up: one explicit, printed choice of backend per process, never at import time.

SPEC §9: `ti.init(arch=ti.gpu)` without CUDA silently picks a software Vulkan device, so the arch is
resolved by name and the one that runs is reported. The offline cache makes re-runs compile in
~0.4 s; `cfg_optimization=False` halves compile time with no runtime change. Taichi's frontend (Python AST
to IR) still runs in every process, cache or not; `_fast_source_positions` takes 40 % off it.
"""
from __future__ import annotations

import os
import sys

from .errors import ConfigError

ARCHS = ("cpu", "gpu", "cuda", "vulkan")
_current: str | None = None


def _cuda_available() -> bool:
    import taichi as ti
    try:
        from taichi._lib import core as _ti_core  # noqa: PLC0415
        return bool(_ti_core.with_cuda()) and _probe(ti.cuda)
    except Exception:  # pragma: no cover - depends on the machine
        return False


def _probe(arch) -> bool:
    """A throwaway init tells whether a device really answers (a driver may be missing)."""
    import taichi as ti
    try:
        ti.init(arch=arch, offline_cache=True, log_level=ti.ERROR)
        ok = ti.lang.impl.current_cfg().arch == arch
        ti.reset()
        return ok
    except Exception:  # pragma: no cover
        return False


_ODD_SPACE = frozenset("\t\n\x0b\x0c\r")


def _wrapper_class():
    """textwrap.TextWrapper with a fast path: a text that fits the width and holds no whitespace but
    spaces wraps to itself without its trailing spaces (nothing at all if it is blank), which is what
    TextWrapper.wrap returns, without its regular expressions (test: the same list on every line of this
    package's sources and the hints under them)."""
    import textwrap

    class FitWrapper(textwrap.TextWrapper):
        def wrap(self, text):
            if len(text) <= self.width and _ODD_SPACE.isdisjoint(text):
                s = text.rstrip(" ")
                return [s] if s else []
            return super().wrap(text)
    return FitWrapper


def _fast_source_positions() -> None:
    """Taichi 1.7's frontend formats every AST node's source position eagerly (`ASTTransformerContext.
    get_pos_info`: the source line and a ^^^ hint under it, each through TextWrapper(width=80).wrap), for
    error messages that are almost never shown: 40 % of the frontend's time, and the frontend runs on every
    process's first call of each kernel, offline cache or not (the crown's first frame at res 32: 21.3 s,
    14.0 s with this). The messages stay the same, character for character."""
    try:
        from taichi.lang.ast import ast_transformer_utils as atu
    except ImportError:  # pragma: no cover - another Taichi layout: leave it as it is
        return
    if getattr(atu, "TextWrapper", None) is not None and not getattr(atu.TextWrapper, "_taichi_sheets", False):
        cls = _wrapper_class()
        cls._taichi_sheets = True
        atu.TextWrapper = cls


def init(arch: str = "cpu", *, debug: bool = False, quiet: bool = False) -> str:
    """Initialise Taichi once for this process and return the arch that runs ("cpu", "cuda", ...).

    "gpu" means CUDA if present, else Vulkan if it is a real device, else an error (never a silent
    software device)."""
    import taichi as ti
    global _current
    if arch not in ARCHS:
        raise ConfigError(f"--arch {arch!r} is not known: valid values are {', '.join(ARCHS)}")
    if _current is not None:
        want = _current if arch == "gpu" and _current in ("cuda", "vulkan") else arch
        if want != _current:
            raise ConfigError(f"Taichi already runs on {_current}; one process uses one arch")
        return _current
    resolved = arch
    if arch == "gpu":
        if _cuda_available():
            resolved = "cuda"
        else:
            raise ConfigError("--arch gpu: no CUDA device was found on this machine "
                              "(valid: cpu, or gpu/cuda where CUDA exists, vulkan for a Vulkan GPU)")
    _fast_source_positions()
    cache = os.environ.get("TAICHI_SHEETS_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "taichi-sheets"))
    ti.init(arch=ti.cpu if resolved == "cpu" else getattr(ti, resolved), unrolling_limit=0,
            default_fp=ti.f32, default_ip=ti.i32, offline_cache=True, offline_cache_file_path=cache,
            cfg_optimization=False, debug=debug, log_level=ti.WARN)
    if resolved == "vulkan" and "llvmpipe" in str(getattr(ti.lang.impl.get_runtime(), "prog", "")).lower():
        raise ConfigError("--arch vulkan found only a software device (llvmpipe); use --arch cpu")
    ran = str(ti.lang.impl.current_cfg().arch).rsplit(".", 1)[-1]
    if resolved != "cpu" and ran != resolved:  # Taichi falls back to the CPU when a device is missing
        ti.reset()
        raise ConfigError(f"--arch {arch}: no {resolved} device answers on this machine (Taichi fell back to "
                          f"{ran}); use --arch cpu, or --arch gpu to take whichever GPU exists")
    _current = resolved
    if not quiet:
        print(f"taichi-sheets: running on Taichi {resolved} backend", file=sys.stderr)
    return resolved


def current() -> str | None:
    return _current


def uses_atomics() -> bool:
    """GPU scatters use atomics over sorted particles; the CPU uses the two-colour slab scatter
    (SPEC §9: 160 ms with atomics vs 16 ms as slabs, 1 M particles)."""
    return _current not in (None, "cpu")

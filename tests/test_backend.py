"""Taichi start-up (backend.py)."""
import textwrap
from pathlib import Path

from taichi_sheets import backend


def test_the_source_position_wrapper_returns_what_textwrap_does():
    """backend.init speeds Taichi's frontend by giving its source-position messages a TextWrapper with a
    fast path for lines that fit; the messages must not change: the same list as textwrap's on every line
    of this package's sources, the ^^^ hints get_pos_info pads under them, and the edge cases (blank,
    tabs, exactly the width, one past it, hyphens)."""
    from taichi.lang.ast import ast_transformer_utils as atu
    assert getattr(atu.TextWrapper, "_taichi_sheets", False)  # installed by init (conftest runs it)
    fast, slow = backend._wrapper_class()(width=80), textwrap.TextWrapper(width=80)
    texts = ["", " ", "    ", "a", "  x = 1  ", "a\tb", "a\rb ", "x" * 80, "x" * 81, " " * 79 + "^", "a  -  b",
             "  well-known-hyphen-words  ", " " * 80, " " * 81]
    for f in Path(backend.__file__).parent.rglob("*.py"):
        for line in f.read_text().splitlines():
            n = len(line) - len(line.lstrip())
            texts += [line, " " * n + "^" * (len(line) - n), (" " * (n + 3) + "^^^").ljust(len(line))]
    assert len(texts) > 10000
    fit = [t for t in texts if len(t) <= 80]
    assert len(fit) > 0.5 * len(texts)  # most take the fast path
    bad = [t for t in texts if fast.wrap(t) != slow.wrap(t)]
    assert not bad, bad[:5]

import os

import pytest

os.environ.setdefault("TAICHI_SHEETS_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "taichi-sheets"))


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    """One Taichi CPU runtime for the whole session (ti.init resets every field)."""
    from taichi_sheets import backend
    backend.init("cpu", quiet=True)
    yield

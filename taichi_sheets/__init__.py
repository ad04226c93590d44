"""taichi-sheets: a FLIP liquid simulator on Taichi that preserves thin sheets."""
__version__ = "0.1.0"

"""Body forces on the grid (SPEC §1.8). Gravity only: the builtin scenes need no viscosity or
surface tension yet (the material presets carry both for the stages that will)."""
import taichi as ti


@ti.kernel
def _gravity(dim: ti.template(), u: ti.types.ndarray(), w: ti.types.ndarray(), dv: ti.f32):
    for I in ti.grouped(u):
        if w[I][1] > 0.0:
            u[I][1] -= dv


def apply(grid, g: float, dt: float) -> None:
    """Explicit gravity along −y: u_y −= g·dt on every open face."""
    _gravity(grid.dim, grid.u, grid.w, g * dt)

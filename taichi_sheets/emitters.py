"""Emitters: a nozzle releases whole lattice layers of particles as the jet advances (flux =
speed·area), each placed where it would be had it left the nozzle mid-substep. With `jitter` > 0
each particle is offset by up to ±jitter·d0 per axis, drawn from (seed, nozzle, layer), so a resumed
run repeats: the lattice disc is mirror-symmetric, and a jet that is too may keep a symmetry that
a real pour's imperfections break (a viscous rope folds in a mirror plane rather than coil)."""
import numpy as np
import taichi as ti

vec3 = ti.types.vector(3, ti.f32)


@ti.kernel
def _hold(dim: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), n: ti.i32, c: vec3, nrm: vec3,
          r: ti.f32, s_hi: ti.f32, vel: vec3):
    """Particles in the nozzle's mouth (0 ≤ s ≤ s_hi along the jet, within its radius) move with it."""
    for p in range(n):
        s = 0.0
        d2 = 0.0
        for a in ti.static(range(dim)):
            d = x[p][a] - c[a]
            s += d * nrm[a]
            d2 += d * d
        if s >= 0.0 and s <= s_hi and d2 - s * s <= r * r:
            for a in ti.static(range(dim)):
                v[p][a] = vel[a]


def _perp_basis(n: np.ndarray) -> np.ndarray:
    if n.size == 2:
        return np.array([[-n[1], n[0]]])
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return np.stack([t1, np.cross(n, t1)])


class NozzleSource:
    def __init__(self, nozzle, d0: float, jitter: float = 0.0, seed: int = 0, index: int = 0):
        self.nozzle, self.d0 = nozzle, d0
        self.jitter, self.seed, self.index = float(jitter), int(seed), int(index)
        self.layers = 0           # layers released so far (the jitter's stream; in the checkpoint)
        self.center = np.asarray(nozzle.center, float)
        v = np.asarray(nozzle.velocity, float)
        self.speed = float(np.linalg.norm(v))
        self.normal = v / self.speed
        basis = _perp_basis(self.normal)
        k = int(np.ceil(nozzle.radius / d0))
        ax = (np.arange(-k, k) + 0.5) * d0
        grid = np.stack(np.meshgrid(*([ax] * len(basis)), indexing="ij"), -1).reshape(-1, len(basis))
        grid = grid[np.linalg.norm(grid, axis=1) <= nozzle.radius]
        self.disc = grid @ basis  # offsets in the nozzle plane
        self.phase = 0.0          # distance the jet has advanced since the last layer (m)

    def active(self, t: float) -> bool:
        return self.nozzle.start <= t < self.nozzle.end

    def _pad(self, a) -> tuple:
        return tuple(float(q) for q in a) + (0.0,) * (3 - len(a))

    def velocity(self, t: float) -> np.ndarray:
        """The jet's velocity at time t (a pulsed nozzle's beat scales it, Nozzle.factor)."""
        return np.asarray(self.nozzle.velocity, float) * self.nozzle.factor(t)

    def hold_particles(self, p, dx: float, t: float = 0.0) -> None:
        """A real nozzle holds the liquid in its mouth at the jet's speed: the rope below hangs from it
        (a viscous stream is anchored there; without this it falls freely). Particles within one cell
        downstream of the disc take the nozzle's velocity."""
        _hold(self.center.size, p.x, p.v, p.n, self._pad(self.center), self._pad(self.normal),
              float(self.nozzle.radius), float(dx), self._pad(self.velocity(t)))

    def held_faces(self, grid, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(flat indices, values) of the MAC faces in the nozzle's mouth and the pipe just above it
        (−2Δx ≤ s ≤ Δx along the jet, within the radius): the viscous solve holds them at the jet's
        velocity, the Dirichlet condition that anchors the stream. Flat order as `viscosity`'s:
        (lin(I, res + 1))·dim + a."""
        dim, dx = grid.dim, grid.dx
        resf = [r + 1 for r in grid.res]
        idx = np.stack(np.meshgrid(*[np.arange(r) for r in resf], indexing="ij"), -1).reshape(-1, dim)
        lin = np.zeros(len(idx), np.int64)
        stride = 1
        for a in range(dim):
            lin += idx[:, a] * stride
            stride *= resf[a]
        out_i, out_v = [], []
        vel = self.velocity(t)
        for a in range(dim):
            pos = (idx + 0.5) * dx
            pos[:, a] = idx[:, a] * dx
            d = pos - self.center
            s = d @ self.normal
            rad2 = np.sum(d * d, axis=1) - s * s
            sel = (s >= -2 * dx) & (s <= dx) & (rad2 <= self.nozzle.radius ** 2)
            out_i.append(lin[sel] * dim + a)
            out_v.append(np.full(int(sel.sum()), vel[a]))
        return np.concatenate(out_i), np.concatenate(out_v)

    def emit(self, t: float, dt: float):
        """Positions and velocity of the layers released during [t, t + dt) (or None)."""
        nz = self.nozzle
        if not (nz.start <= t < nz.end) or len(self.disc) == 0:
            return None
        w = nz.factor(t + 0.5 * dt)  # a pulsed jet's speed at mid-substep
        p1 = self.phase + self.speed * w * dt
        k = int(p1 // self.d0)
        self.phase = p1 - k * self.d0
        if k == 0:
            return None
        travelled = p1 - self.d0 * np.arange(1, k + 1)
        pos = self.center + travelled[:, None, None] * self.normal + self.disc[None]
        if self.jitter > 0:
            a = self.jitter * self.d0
            for j in range(k):
                rng = np.random.default_rng((self.seed, self.index, self.layers + j))
                pos[j] += rng.uniform(-a, a, size=self.disc.shape)
        self.layers += k
        return pos.reshape(-1, self.center.size), np.asarray(nz.velocity, float) * w

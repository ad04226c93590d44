"""Shared @ti.func helpers: the two SPH kernels of SPEC §1 and the grid's index maps.

Cell arrays are flat (x fastest, the last axis slowest: the cell sort's order); face arrays are
(res + 1)-shaped vector arrays whose component a at index I is the face on the lower side of
cell I along a, at x_a = I_a·Δx and x_b = (I_b + ½)·Δx (b ≠ a).
"""
import taichi as ti

ivec3 = ti.types.vector(3, ti.i32)


@ti.func
def w_sharp(r2, h):
    """SPEC §1: h²/max(r², ε) − 1 inside h (ε = 1e-5·h²); resamples so that u(x_i) ≈ u_i."""
    w = 0.0
    if r2 < h * h:
        w = h * h / ti.max(r2, 1e-5 * h * h) - 1.0
    return w


@ti.func
def w_smooth(r2, h):
    """SPEC §1: 1 − r²/h² inside h; averages (density, covariance, springs)."""
    w = 0.0
    if r2 < h * h:
        w = 1.0 - r2 / (h * h)
    return w


@ti.func
def lin(dim: ti.template(), I, res):
    """Flat index of cell I in a grid of `res` cells (ivec3, unused axes 1)."""
    c = I[0]
    if ti.static(dim >= 2):
        c += res[0] * I[1]
    if ti.static(dim == 3):
        c += res[0] * res[1] * I[2]
    return c


@ti.func
def unlin(dim: ti.template(), c, res):
    I = ti.Vector([0] * dim)
    I[0] = c % res[0]
    if ti.static(dim == 2):
        I[1] = c // res[0]
    if ti.static(dim == 3):
        I[1] = (c // res[0]) % res[1]
        I[2] = c // (res[0] * res[1])
    return I


@ti.func
def cell_of(dim: ti.template(), xp, dx, res):
    """Integer coordinates of the cell holding xp, clamped into the grid."""
    I = ti.Vector([0] * dim)
    for a in ti.static(range(dim)):
        I[a] = ti.min(ti.max(ti.cast(ti.floor(xp[a] / dx), ti.i32), 0), res[a] - 1)
    return I


@ti.func
def face_exists(dim: ti.template(), I, a: ti.template(), res):
    """The a-face at index I lies on the grid: its other axes index cells (I_b < res_b), as a face
    array one larger on every axis also holds indices past them."""
    ok = True
    for b in ti.static(range(dim)):
        if b != a and I[b] >= res[b]:
            ok = False
    return ok


@ti.func
def inside(dim: ti.template(), I, res):
    ok = True
    for a in ti.static(range(dim)):
        if I[a] < 0 or I[a] >= res[a]:
            ok = False
    return ok


@ti.func
def ncells(dim: ti.template(), res):
    n = res[0]
    for a in ti.static(range(1, dim)):
        n *= res[a]
    return n


@ti.func
def unit(dim: ti.template(), a):
    e = ti.Vector([0] * dim)
    e[a] = 1
    return e


@ti.func
def face_cell(dim: ti.template(), a: ti.template(), x, dx, res):
    """The lower corner of the 2^d faces of component a around x and x's fractions between them
    (clamped to the faces that exist)."""
    g = x / dx - 0.5
    g[a] += 0.5
    base = ti.Vector([0] * dim)
    f = ti.Vector([0.0] * dim)
    for b in ti.static(range(dim)):
        hi = res[b] - 1 + (1 if b == a else 0)  # last face index along b
        gb = ti.min(ti.max(g[b], 0.0), ti.cast(hi, ti.f32))
        base[b] = ti.min(ti.cast(ti.floor(gb), ti.i32), hi - 1)
        f[b] = gb - base[b]
    return base, f


@ti.func
def sample_faces(dim: ti.template(), u: ti.template(), a: ti.template(), x, dx, res):
    """Multilinear interpolation of face component a at position x (m)."""
    base, f = face_cell(dim, a, x, dx, res)
    s = 0.0
    for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
        wgt = 1.0
        for b in ti.static(range(dim)):
            wgt *= f[b] if o[b] == 1 else 1.0 - f[b]
        s += wgt * u[base + o][a]
    return s


@ti.func
def sample_velocity(dim: ti.template(), u: ti.template(), x, dx, res):
    v = ti.Vector([0.0] * dim)
    for a in ti.static(range(dim)):
        v[a] = sample_faces(dim, u, a, x, dx, res)
    return v


@ti.func
def sample_velocity_gradient(dim: ti.template(), u: ti.template(), x, dx, res):
    """∂u_a/∂x_b (row a, column b) of the multilinear face interpolant at x: APIC's affine velocity
    C_p (Jiang et al. 2015, with Δx-spaced multilinear weights: C = Σ_i u_i ∇w_i(x_p)). Exact for a
    linear field, so a rigid rotation's C is its rotation rate."""
    G = ti.Matrix([[0.0] * dim for _ in range(dim)])
    for a in ti.static(range(dim)):
        base, f = face_cell(dim, a, x, dx, res)
        for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
            ua = u[base + o][a]
            for c in ti.static(range(dim)):
                dw = 1.0 / dx
                for b in ti.static(range(dim)):
                    if b != c:
                        dw *= f[b] if o[b] == 1 else 1.0 - f[b]
                G[a, c] += (dw if o[c] == 1 else -dw) * ua
    return G


@ti.func
def sample_nodes(dim: ti.template(), phi: ti.template(), x, dx, res):
    """Multilinear interpolation of a node field (shape res + 1) at x; returns value and gradient."""
    g = x / dx
    base = ti.Vector([0] * dim)
    f = ti.Vector([0.0] * dim)
    for b in ti.static(range(dim)):
        gb = ti.min(ti.max(g[b], 0.0), ti.cast(res[b], ti.f32))
        base[b] = ti.min(ti.cast(ti.floor(gb), ti.i32), res[b] - 1)
        f[b] = gb - base[b]
    val = 0.0
    grad = ti.Vector([0.0] * dim)
    for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
        wgt = 1.0
        for b in ti.static(range(dim)):
            wgt *= f[b] if o[b] == 1 else 1.0 - f[b]
        pv = phi[base + o]
        val += wgt * pv
        for c in ti.static(range(dim)):
            dw = 1.0 / dx
            for b in ti.static(range(dim)):
                if b != c:
                    dw *= f[b] if o[b] == 1 else 1.0 - f[b]
            grad[c] += (dw if o[c] == 1 else -dw) * pv
    return val, grad


@ti.func
def sym_eig(dim: ti.template(), A):
    """Eigen-decomposition of a symmetric d×d matrix by cyclic Jacobi rotations (each updating only
    rows and columns p, q), eigenvalues sorted σ1 ≥ … ≥ σd with eigenvectors as the columns of V.
    (`ti.sym_eig` returns wrong vectors for block-diagonal 3×3 input, which an axis-aligned
    lattice's covariance is.)"""
    V = ti.Matrix.identity(ti.f32, dim)
    for _ in ti.static(range(5 if dim == 3 else 1)):
        for pq in ti.static([(0, 1), (0, 2), (1, 2)] if dim == 3 else [(0, 1)]):
            p, q = ti.static(pq[0], pq[1])
            apq = A[p, q]
            if ti.abs(apq) > 1e-30 + 1e-12 * (ti.abs(A[p, p]) + ti.abs(A[q, q])):
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (ti.abs(theta) + ti.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / ti.sqrt(t * t + 1.0)
                s = t * c
                A[p, p] -= t * apq
                A[q, q] += t * apq
                A[p, q] = 0.0
                A[q, p] = 0.0
                for r in ti.static(range(dim)):
                    if ti.static(r != p and r != q):
                        arp, arq = A[r, p], A[r, q]
                        A[r, p] = c * arp - s * arq
                        A[p, r] = A[r, p]
                        A[r, q] = s * arp + c * arq
                        A[q, r] = A[r, q]
                for r in ti.static(range(dim)):
                    vrp, vrq = V[r, p], V[r, q]
                    V[r, p] = c * vrp - s * vrq
                    V[r, q] = s * vrp + c * vrq
    ev = ti.Vector([A[k, k] for k in ti.static(range(dim))])
    for _ in ti.static(range(dim - 1)):  # bubble sort, descending
        for k in ti.static(range(dim - 1)):
            if ev[k] < ev[k + 1]:
                tmp = ev[k]
                ev[k] = ev[k + 1]
                ev[k + 1] = tmp
                for r in ti.static(range(dim)):
                    tv = V[r, k]
                    V[r, k] = V[r, k + 1]
                    V[r, k + 1] = tv
    return ev, V


@ti.func
def hash01(a, b, c):
    """A reproducible uniform number in [0, 1) from three integers (PCG-style mixing): random
    decisions that do not depend on thread order."""
    h = ti.cast(a, ti.u32) * ti.u32(747796405) + ti.cast(b, ti.u32) * ti.u32(2891336453) + \
        ti.cast(c, ti.u32) * ti.u32(277803737) + ti.u32(1442695041)
    h = ((h >> ((h >> ti.u32(28)) + ti.u32(4))) ^ h) * ti.u32(277803737)
    h = (h >> ti.u32(22)) ^ h
    return ti.cast(h >> ti.u32(8), ti.f32) / 16777216.0


@ti.func
def rows_begin(dim: ti.template(), y, h, dx, res):
    """Start a neighbour gather around y with radius h over the cell-sorted particles: the cells a
    ball of radius h can touch form rows along x, and the particles of a row of cells are
    contiguous in the sort, so a gather is a few contiguous ranges. Returns the inclusive row
    index bounds (lo, hi) along axes 1 and 2 (2D: axis 2 is the single row 0), for loops
    `for r1 in range(lo[0], hi[0] + 1): for r2 in range(lo[1], hi[1] + 1): row_span(...)`."""
    lo = ti.Vector([0, 0])
    hi = ti.Vector([0, 0])
    for b in ti.static(range(1, dim)):
        lo[b - 1] = ti.max(ti.cast(ti.floor((y[b] - h) / dx), ti.i32), 0)
        hi[b - 1] = ti.min(ti.cast(ti.floor((y[b] + h) / dx), ti.i32), res[b] - 1)
    return lo, hi


@ti.func
def row_span(dim: ti.template(), r1, r2, y, h, dx, res, start: ti.template()):
    """Particle range [p0, p1) of the row of cells (·, r1, r2), clipped along x to the ball (a row
    the ball misses is empty)."""
    t1 = ti.max(ti.max(r1 * dx - y[1], y[1] - (r1 + 1) * dx), 0.0)
    d2 = t1 * t1
    if ti.static(dim == 3):
        t2 = ti.max(ti.max(r2 * dx - y[2], y[2] - (r2 + 1) * dx), 0.0)
        d2 += t2 * t2
    p0, p1 = 0, 0
    if d2 < h * h:
        rx = ti.sqrt(h * h - d2)
        a = ti.max(ti.cast(ti.floor((y[0] - rx) / dx), ti.i32), 0)
        e = ti.min(ti.cast(ti.floor((y[0] + rx) / dx), ti.i32), res[0] - 1)
        if a <= e:
            row = r1 * res[0]
            if ti.static(dim == 3):
                row += r2 * res[0] * res[1]
            p0 = start[row + a]
            p1 = start[row + e + 1]
    return p0, p1


@ti.func
def rows_begin_union(dim: ti.template(), G: ti.template(), Y, h, dx, res):
    """`rows_begin` for the union of G balls of radius h around the rows of Y (G × dim)."""
    y0 = ti.Vector([Y[0, a] for a in ti.static(range(dim))])
    lo, hi = rows_begin(dim, y0, h, dx, res)
    for q in ti.static(range(1, G)):
        yq = ti.Vector([Y[q, a] for a in ti.static(range(dim))])
        l2, h2 = rows_begin(dim, yq, h, dx, res)
        lo = ti.min(lo, l2)
        hi = ti.max(hi, h2)
    return lo, hi


@ti.func
def row_span_union(dim: ti.template(), G: ti.template(), r1, r2, Y, h, dx, res, start: ti.template()):
    """The particle range covering row (·, r1, r2) for all G centres: each centre's ball-clipped
    span, merged (for centres that are neighbours in the sort the spans overlap). A gather for
    several centres at once shares each visited particle's load and each row's setup; the
    particles outside a centre's ball only add zero weights."""
    p0, p1 = 1 << 30, 0
    for q in ti.static(range(G)):
        y = ti.Vector([Y[q, a] for a in ti.static(range(dim))])
        a0, a1 = row_span(dim, r1, r2, y, h, dx, res, start)
        if a1 > a0:
            p0 = ti.min(p0, a0)
            p1 = ti.max(p1, a1)
    return p0, ti.max(p1, p0)


@ti.func
def depth(rho):
    """Depth below a flat surface (in cells; < 0 outside) at which the quadratic B-spline density of a
    half-space reads ρ: the inverse of its CDF, (t + 1.5)³/6 for t < −½, 0.5 + 0.75t − t³/3 for
    |t| ≤ ½, 1 − (1.5 − t)³/6 for t > ½ (Newton on the middle piece). Clamped to ±1.5 where the
    density is flat (0 or 1)."""
    r = ti.min(ti.max(rho, 0.0), 1.0)
    d = 0.0
    if r <= 1.0 / 6.0:
        d = ti.pow(6.0 * r, 1.0 / 3.0) - 1.5
    elif r >= 5.0 / 6.0:
        d = 1.5 - ti.pow(6.0 * (1.0 - r), 1.0 / 3.0)
    else:
        d = (r - 0.5) / 0.75
        for _ in ti.static(range(3)):
            d -= (0.5 + 0.75 * d - d * d * d / 3.0 - r) / (0.75 - d * d)
    return d


@ti.func
def block_total(part: ti.template(), nb):
    """The sum of `nb` block sums in one serial pass, in block order: a blocked reduction that is
    reproducible bit for bit (float atomics would sum in thread order)."""
    tot = ti.cast(0.0, ti.f64)
    ti.loop_config(serialize=True)
    for blk in range(nb):
        tot += part[blk]
    return tot

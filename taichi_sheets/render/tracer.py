"""A headless ray tracer in Taichi kernels (runs wherever Taichi runs, `ti.cpu` included).

It ray-marches the reconstructed surface field (the liquid is where f > level), refines each
crossing by bisection, and shades the liquid as a dielectric: Fresnel (Schlick) reflection of the
environment, refraction in and out (Snell), Beer–Lambert absorption along the path inside, and a
single-scattering term for murky liquids. The environment is a daylight sky (a zenith-to-horizon
gradient, a sun disc with its glow) over a matte checkered ground (y = 0) lit by the sun and the sky;
the liquid's shadow is the Beer–Lambert transmittance of a ray towards the sun, soft where the field is
thin. The domain's side walls may be drawn as a container (`tank`): matte walls seen from inside only
(a cutaway: the near walls are left out so the liquid shows) or thin glass (Fresnel reflection of the
sky, a faint green transmission, darker edges). A few jittered samples per pixel (deterministic
hash, so two renders are identical), the ACES filmic tone curve (Narkowicz 2015's fit), sRGB gamma.
Props (a scene's cylinder colliders, a nozzle) are matte capped cylinders. Shading normals may come from a second, smoother field (`nfield`) than the one that places the surface,
so that a calm surface shades smoothly while thin sheets and drops keep their shape.
"""
import taichi as ti

from ..funcs import hash01

vec3 = ti.types.vector(3, ti.f32)


@ti.func
def _cell(p, origin, h, nres):
    """The field cell holding p: (inside the field, its lowest node, p's fractions within it)."""
    g = (p - origin) / h
    inside = True
    for a in ti.static(range(3)):
        if g[a] < 0.0 or g[a] > nres[a] - 1.001:
            inside = False
    base = ti.cast(ti.floor(g), ti.i32)
    return inside, base, g - base


@ti.func
def _weight(f, o: ti.template()):
    """Trilinear weight of corner o of a cell at fractions f."""
    w = 1.0
    for a in ti.static(range(3)):
        w *= f[a] if o[a] == 1 else 1.0 - f[a]
    return w


@ti.func
def _sample(field: ti.template(), p, origin, h, nres):
    val = 0.0
    inside, base, f = _cell(p, origin, h, nres)
    if inside:
        for o in ti.static(ti.grouped(ti.ndrange(2, 2, 2))):
            val += _weight(f, o) * field[base + o]
    return val


@ti.func
def _node_gradient(field: ti.template(), I, nres):
    """Central differences at node I (one-sided at the field's border)."""
    g = ti.Vector([0.0, 0.0, 0.0])
    for a in ti.static(range(3)):
        i0 = ti.max(I[a] - 1, 0)
        i1 = ti.min(I[a] + 1, nres[a] - 1)
        lo = I
        hi = I
        lo[a] = i0
        hi[a] = i1
        g[a] = (field[hi] - field[lo]) / ti.max(ti.cast(i1 - i0, ti.f32), 1.0)
    return g


@ti.func
def _gradient(field: ti.template(), p, origin, h, nres):
    """The field's gradient at p, trilinear between the nodes' central differences: normals that vary
    continuously across cells (the gradient of the trilinear field itself jumps at every cell face,
    which shaded a smooth wall as stair-step ridges)."""
    out = ti.Vector([0.0, 0.0, 0.0])
    inside, base, f = _cell(p, origin, h, nres)
    if inside:
        for o in ti.static(ti.grouped(ti.ndrange(2, 2, 2))):
            out += _weight(f, o) * _node_gradient(field, base + o, nres)
    return out / h


@ti.func
def _box(o, d, lo, hi):
    """Ray-box slab test: (t_near, t_far); empty when t_near > t_far."""
    t0, t1 = -1e30, 1e30
    for a in ti.static(range(3)):
        inv = 1.0 / d[a] if ti.abs(d[a]) > 1e-12 else 1e30
        ta = (lo[a] - o[a]) * inv
        tb = (hi[a] - o[a]) * inv
        t0 = ti.max(t0, ti.min(ta, tb))
        t1 = ti.min(t1, ti.max(ta, tb))
    return t0, t1


@ti.func
def _march(field: ti.template(), o, d, want_inside, origin, h, nres, level, lo, hi):
    """First crossing along o + t·d into (want_inside) or out of the liquid; (hit, t)."""
    t0, t1 = _box(o, d, lo, hi)
    t0 = ti.max(t0, 0.0)
    hit = False
    t_hit = 0.0
    step = 0.6 * h
    if t0 < t1:
        t = t0
        prev = t
        while t <= t1 and not hit:
            v = _sample(field, o + t * d, origin, h, nres)
            if (v > level) == want_inside:
                a, b = prev, t
                for _ in range(8):  # bisection (a runtime loop: unrolled, each march inlines 9 samples)
                    m = 0.5 * (a + b)
                    if (_sample(field, o + m * d, origin, h, nres) > level) == want_inside:
                        b = m
                    else:
                        a = m
                hit = True
                t_hit = b
            prev = t
            t += step
    return hit, t_hit


@ti.func
def _inside_length(field: ti.template(), o, d, origin, h, nres, level, lo, hi):
    """Length of liquid crossed along o + t·d, t > 0 (for shadows), smoothed near the surface."""
    t0, t1 = _box(o, d, lo, hi)
    t0 = ti.max(t0, 0.0)
    L = 0.0
    step = 1.0 * h
    if t0 < t1:
        t = t0
        while t <= t1:
            v = _sample(field, o + t * d, origin, h, nres)
            L += ti.min(ti.max(v / (2.0 * level), 0.0), 1.0) * step
            t += step
    return L


@ti.func
def _sky(d, sun):
    """Daylight, in linear units where the sunlit ground is about 1."""
    up = ti.max(d[1], 0.0)
    t = ti.pow(1.0 - up, 3.0)
    col = (1.0 - t) * ti.Vector([0.22, 0.42, 0.85]) + t * ti.Vector([0.78, 0.86, 0.98])
    s = ti.max(d.dot(sun), 0.0)
    col += ti.Vector([1.0, 0.93, 0.8]) * (40.0 * ti.cast(s > 0.99985, ti.f32) + 0.6 * ti.pow(s, 60.0) +
                                          0.15 * ti.pow(s, 6.0))
    return 1.1 * col


@ti.func
def _wall_hit(o, d, t_max, k: ti.template(), dom_hi):
    """The ray o + t·d against side wall k (0: x = 0, 1: x = X, 2: z = 0, 3: z = Z), up to the domain's
    height: (hit, t, outward normal, distance to the wall's nearest edge)."""
    a = 0 if k < 2 else 2
    w = 0.0 if k % 2 == 0 else dom_hi[a]
    n = ti.Vector([0.0, 0.0, 0.0])
    n[a] = -1.0 if k % 2 == 0 else 1.0
    hit = False
    t = 0.0
    edge = 0.0
    if ti.abs(d[a]) > 1e-9:
        t = (w - o[a]) / d[a]
        if t > 1e-6 and t < t_max:
            q = o + t * d
            b = 2 - a
            if q[1] >= 0.0 and q[1] <= dom_hi[1] and q[b] >= 0.0 and q[b] <= dom_hi[b]:
                hit = True
                edge = ti.min(ti.min(q[b], dom_hi[b] - q[b]), dom_hi[1] - q[1])
    return hit, t, n, edge


@ti.func
def _glass(o, d, t_max, sun, dom_hi, col):
    """col seen through the thin glass walls that o + t·d crosses before t_max: each transmits
    (1 − F)·tint and reflects F of the sky; the walls' edges are drawn darker."""
    out = col
    for k in ti.static(range(4)):
        hit, t, n, edge = _wall_hit(o, d, t_max, k, dom_hi)
        if hit:
            c = ti.abs(d.dot(n))
            F = _fresnel(c, 1.5)
            refl = d - 2.0 * d.dot(n) * n
            frame = 0.45 if edge < 0.006 * ti.max(dom_hi[0], dom_hi[2]) else 1.0
            out = frame * ((1.0 - F) * ti.Vector([0.93, 0.97, 0.95]) * out + F * _sky(refl, sun))
    return out


@ti.func
def _prop_hit(o, d, props: ti.template(), k, t_max):
    """The ray o + t·d against prop k, a capped cylinder (centre, unit axis, radius, half length):
    (hit, t, outward normal)."""
    c = ti.Vector([props[k, 0], props[k, 1], props[k, 2]])
    a = ti.Vector([props[k, 3], props[k, 4], props[k, 5]])
    r, half = props[k, 6], props[k, 7]
    oc = o - c
    oa, da = oc.dot(a), d.dot(a)
    op, dp = oc - oa * a, d - da * a
    hit = False
    t_hit = t_max
    n = ti.Vector([0.0, 1.0, 0.0])
    A = dp.dot(dp)
    if A > 1e-12:   # the side
        B = op.dot(dp)
        C = op.dot(op) - r * r
        disc = B * B - A * C
        if disc >= 0.0:
            sq = ti.sqrt(disc)
            for sgn in ti.static((-1.0, 1.0)):
                t = (-B + sgn * sq) / A
                if t > 1e-7 and t < t_hit and ti.abs(oa + t * da) <= half:
                    hit = True
                    t_hit = t
                    n = (op + t * dp).normalized(1e-12)
    if ti.abs(da) > 1e-12:   # the caps
        for sgn in ti.static((-1.0, 1.0)):
            t = (sgn * half - oa) / da
            if t > 1e-7 and t < t_hit and (op + t * dp).norm_sqr() <= r * r:
                hit = True
                t_hit = t
                n = sgn * a
    return hit, t_hit, n


@ti.func
def _props_nearest(o, d, props: ti.template(), n_props, t_max):
    """The nearest prop along the ray before t_max: (hit, t, outward normal)."""
    hit = False
    t_best = t_max
    n_best = ti.Vector([0.0, 1.0, 0.0])
    for k in range(n_props):
        hk, tk, nk = _prop_hit(o, d, props, k, t_best)
        if hk:
            hit = True
            t_best = tk
            n_best = nk
    return hit, t_best, n_best


@ti.func
def _prop_shade(field: ti.template(), q, n, sun, origin, h, nres, level, lo, hi, sig_shadow):
    """A matte slate-grey prop (plate, nozzle), darker than the floor so that it reads against it, lit by
    the sun, shadowed by the liquid, and the sky."""
    L = _inside_length(field, q + 1e-4 * n + 1e-4 * sun, sun, origin, h, nres, level, lo, hi)
    shadow = ti.exp(-sig_shadow * L) if n.dot(sun) > 0.0 else 0.0
    light = 0.45 * (0.6 + 0.4 * ti.max(n[1], 0.0)) + 1.4 * shadow * ti.max(n.dot(sun), 0.0)
    return 0.2 * light * ti.Vector([0.85, 0.9, 1.0])


@ti.func
def _environment(field: ti.template(), o, d, sun, origin, h, nres, level, lo, hi, checker, sig_shadow,
                 wall_p, wall_n, wall_on, dom_hi, tank, props: ti.template(), n_props):
    """What a ray leaving the liquid sees: sky, the checkered ground (y = 0) with the liquid's shadow,
    a scene's wall (a collider's plane, clipped to the domain [0, dom_hi]) in front of both, and the
    container's walls (`tank` 1: matte, seen from inside; 2: glass)."""
    col = _sky(d, sun)
    t_ground = 1e30
    if d[1] < -1e-6:
        t = -o[1] / d[1]
        if t > 0.0:
            t_ground = t
            g = o + t * d
            cx = ti.cast(ti.floor(g[0] / checker), ti.i32)
            cz = ti.cast(ti.floor(g[2] / checker), ti.i32)
            base = 0.34 if (cx + cz) % 2 == 0 else 0.28   # a grey studio floor
            L = _inside_length(field, g + 1e-4 * sun, sun, origin, h, nres, level, lo, hi)
            shadow = ti.exp(-sig_shadow * L)
            light = 0.45 * ti.Vector([0.8, 0.88, 1.0]) + 1.5 * shadow * ti.max(sun[1], 0.0) * ti.Vector(
                [1.0, 0.95, 0.85])
            far = ti.exp(-0.012 * t / checker)   # aerial perspective towards the horizon
            col = far * base * light + (1.0 - far) * _sky(ti.Vector([d[0], 0.02, d[2]]).normalized(), sun)
    t_end = t_ground
    if wall_on != 0:
        dn = d.dot(wall_n)
        if ti.abs(dn) > 1e-6:
            t = (wall_p - o).dot(wall_n) / dn
            if t > 0.0 and t < t_ground:
                q = o + t * d
                eps = 1e-6
                if q[0] >= -eps and q[1] >= -eps and q[2] >= -eps and q[0] <= dom_hi[0] + eps and \
                        q[1] <= dom_hi[1] + eps and q[2] <= dom_hi[2] + eps:
                    n = wall_n if dn < 0.0 else -wall_n   # the side the ray comes from
                    L = _inside_length(field, q + 1e-4 * sun, sun, origin, h, nres, level, lo, hi)
                    shadow = ti.exp(-sig_shadow * L) if n.dot(sun) > 0.0 else 0.0
                    light = 0.4 + 1.2 * shadow * ti.max(n.dot(sun), 0.0)
                    col = 0.55 * light * ti.Vector([0.96, 0.95, 0.92])  # a pale tiled wall
                    t_end = t
    hp, tp, npr = _props_nearest(o, d, props, n_props, t_end)
    if hp:
        col = _prop_shade(field, o + tp * d, npr, sun, origin, h, nres, level, lo, hi, sig_shadow)
        t_end = tp
    if tank == 1:   # matte: a wall the ray meets from inside the box (its inner face) is opaque
        t_w = t_end
        for k in ti.static(range(4)):
            hit, t, n, edge = _wall_hit(o, d, t_w, k, dom_hi)
            if hit and d.dot(n) > 0.0:
                q = o + t * d
                L = _inside_length(field, q - 1e-4 * n + 1e-4 * sun, sun, origin, h, nres, level, lo, hi)
                lit = ti.max(-n.dot(sun), 0.0)
                shadow = ti.exp(-sig_shadow * L)
                col = 0.5 * (0.45 + 1.3 * shadow * lit) * ti.Vector([0.82, 0.8, 0.76])
                if edge < 0.006 * ti.max(dom_hi[0], dom_hi[2]):
                    col *= 0.6
                t_w = t
    elif tank == 2:
        col = _glass(o, d, t_end, sun, dom_hi, col)
    return col


@ti.func
def _refract(d, n, eta):
    """Snell: refract unit d through a surface with unit normal n (facing d's origin side), index
    ratio eta = n1/n2; (ok, direction), not ok on total internal reflection."""
    c = -n.dot(d)
    k = 1.0 - eta * eta * (1.0 - c * c)
    out = d
    ok = k >= 0.0
    if ok:
        out = (eta * d + (eta * c - ti.sqrt(k)) * n).normalized()
    return ok, out


@ti.func
def _fresnel(c, ior):
    r0 = (1.0 - ior) / (1.0 + ior)
    r0 *= r0
    return r0 + (1.0 - r0) * ti.pow(1.0 - ti.min(ti.max(c, 0.0), 1.0), 5.0)


@ti.kernel
def render(field: ti.types.ndarray(), nfield: ti.types.ndarray(), origin: vec3, h: ti.f32, nres: ti.types.vector(3, ti.i32), level: ti.f32,
           lo: vec3, hi: vec3, cam: vec3, fwd: vec3, right: vec3, up: vec3, tan_half: ti.f32, width: ti.i32,
           height: ti.i32, spp: ti.i32, sun: vec3, checker: ti.f32, ior: ti.f32, sigma_a: vec3, sigma_s: ti.f32,
           albedo: vec3, sig_shadow: ti.f32, wall_p: vec3, wall_n: vec3, wall_on: ti.i32, dom_hi: vec3,
           bub: ti.types.ndarray(), bub_on: ti.i32, bub_r: ti.f32, tank: ti.i32, exposure: ti.f32,
           props: ti.types.ndarray(), n_props: ti.i32, img: ti.types.ndarray()):
    aspect = width / height
    for px, py in ti.ndrange(width, height):
        acc = ti.Vector([0.0, 0.0, 0.0])
        for s in range(spp):
            jx = hash01(px, py, 2 * s) if spp > 1 else 0.5
            jy = hash01(px, py, 2 * s + 1) if spp > 1 else 0.5
            u = (2.0 * (px + jx) / width - 1.0) * tan_half * aspect
            v = (1.0 - 2.0 * (py + jy) / height) * tan_half
            d = (fwd + u * right + v * up).normalized()
            col = ti.Vector([0.0, 0.0, 0.0])
            hit, t = _march(field, cam, d, True, origin, h, nres, level, lo, hi)
            if not hit:
                col = _environment(field, cam, d, sun, origin, h, nres, level, lo, hi, checker, sig_shadow,
                                   wall_p, wall_n, wall_on, dom_hi, tank, props, n_props)
            else:
                p = cam + t * d
                n = -_gradient(nfield, p, origin, h, nres).normalized(1e-12)   # outward (shading normal)
                if n.dot(d) > 0.0:
                    n = -n
                F = _fresnel(-n.dot(d), ior)
                refl = d - 2.0 * d.dot(n) * n
                col = F * _environment(field, p + 2e-3 * h * n, refl, sun, origin, h, nres, level, lo, hi, checker,
                                       sig_shadow, wall_p, wall_n, wall_on, dom_hi, tank, props, n_props)
                ok, dt = _refract(d, n, 1.0 / ior)
                if ok:
                    q0 = p - 0.5 * h * n
                    hit2, t2 = _march(field, q0, dt, False, origin, h, nres, level, lo, hi)
                    L = t2 + 0.5 * h
                    q = q0 + t2 * dt
                    out_d = dt
                    if hit2:
                        n2 = _gradient(nfield, q, origin, h, nres).normalized(1e-12)  # inward → facing the inside
                        n2 = -n2
                        if n2.dot(dt) > 0.0:
                            n2 = -n2
                        ok2, d2 = _refract(dt, n2, ior)
                        out_d = d2 if ok2 else dt - 2.0 * dt.dot(n2) * n2
                    start = q + 0.5 * h * out_d
                    sig_bg = sig_shadow
                    # liquid lying on the floor: the ray inside meets the floor before it leaves the liquid,
                    # and sees the floor under it, lit through the liquid by its own attenuation (the soft
                    # shadow's stronger coefficient is for the floor beside a drop, where a real one throws
                    # caustics and a shadow; under a film the floor is about as bright as around it)
                    if dt[1] < -1e-6:
                        t_floor = ti.max(-q0[1] / dt[1], 0.0)
                        if not hit2 or t_floor < t2:
                            L = t_floor + 0.5 * h
                            out_d = dt
                            start = q0 + t_floor * dt
                            start[1] = 1e-4 * h
                            sig_bg = (sigma_a[0] + sigma_a[1] + sigma_a[2]) / 3.0 + sigma_s
                    bg = _environment(field, start, out_d, sun, origin, h, nres, level, lo, hi, checker,
                                      sig_bg, wall_p, wall_n, wall_on, dom_hi, tank, props, n_props)
                    # an air bubble on the way (index 1 inside the liquid's): it reflects by Fresnel, totally
                    # beyond the critical angle (its rim), and the light through it skips its chord
                    F_b = 0.0
                    chord = 0.0
                    env_b = ti.Vector([0.0, 0.0, 0.0])
                    t_in = L
                    if bub_on != 0:
                        hb, tb = _march(bub, q0, dt, True, origin, h, nres, 0.5, lo, hi)
                        if hb and tb < t2:
                            pb = q0 + tb * dt
                            nb = -_gradient(bub, pb, origin, h, nres).normalized(1e-12)  # out of the bubble
                            if nb.dot(dt) > 0.0:
                                nb = -nb
                            okb, _ = _refract(dt, nb, ior)
                            F_b = 1.0
                            if okb:
                                sin_t2 = ior * ior * (1.0 - nb.dot(dt) ** 2)
                                F_b = _fresnel(ti.sqrt(ti.max(1.0 - sin_t2, 0.0)), ior)  # Schlick on the air side
                            # what its rim mirrors is the liquid around it, lit only by the light it
                            # scatters: the dark outline that makes bubbles in honey read
                            env_b = 0.12 * albedo * (0.35 + 0.65 * ti.max(sun[1], 0.0))
                            t_in = tb + 0.5 * h
                            chord = ti.min(2.0 * bub_r * ti.abs(nb.dot(dt)), L)  # a sphere's chord
                    Tb = ti.exp(-(sigma_a + sigma_s) * (L - chord))          # Beer–Lambert
                    scat = (1.0 - ti.exp(-sigma_s * L)) * albedo * (0.35 + 0.65 * ti.max(sun[1], 0.0))
                    T_in = ti.exp(-(sigma_a + sigma_s) * t_in)               # to the bubble
                    col += (1.0 - F) * ((1.0 - F_b) * Tb * bg + F_b * T_in * env_b + scat)
                hp, tp, npr = _props_nearest(cam, d, props, n_props, t)
                if hp:   # a prop in front of the liquid hides it
                    col = _prop_shade(field, cam + tp * d, npr, sun, origin, h, nres, level, lo, hi, sig_shadow)
                if tank == 2:   # the near glass between the camera and the liquid
                    col = _glass(cam, d, t, sun, dom_hi, col)
            acc += col
        x = exposure * acc / spp
        c = (x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)   # ACES filmic (Narkowicz 2015)
        for k in ti.static(range(3)):
            v = ti.min(ti.max(c[k], 0.0), 1.0)
            img[py, px, k] = 12.92 * v if v <= 0.0031308 else 1.055 * ti.pow(v, 1.0 / 2.4) - 0.055   # sRGB

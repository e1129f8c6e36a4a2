"""``ti.func`` twins of `ti_tendon.physics`: the element law, stiffness, capsule
geometry and lever rule, for use inside Taichi kernels (the package's own and
users').  Units: mm, N, MPa.  Each function is tested against its NumPy twin on
random inputs (tests/test_physics.py); see `ti_tendon.physics` for the
mechanics and the conventions (packed symmetric slots, slack scale).
"""
import taichi as ti

from ..physics import (BONE, CAPSULE, CYLINDER, LAW_SLOTS, LINEAR, ROD, SPHERE,  # noqa: F401
                       STRING, TOE, TOE_SHAPE, TOE_STRAIN, XX, XY, XZ, YY, YZ, ZZ)  # constants
from ..wrapping import (CYLINDER_REACH, CROSSING_DONE, CROSSING_MARGIN, CROSSING_POLISH,  # noqa: F401
                        CROSSING_SCAN, CROSSING_SECANT, CROSSING_SECANT_BASE, CROSSING_STEPS,
                        CROSSING_WARM, END_TOUCH, HOLD_ANGLE, RIM_AT_A, RIM_AT_B, RIM_NONE)

vec2 = ti.math.vec2
vec3 = ti.math.vec3
mat2 = ti.math.mat2
mat3 = ti.math.mat3
# A packed symmetric 3×3 (6 numbers in SYM3_SLOTS order) is built with ti.Vector([...]):
# a type made here with ti.types.vector(6, float) is bound to f32 at import time
# (found by tests/test_physics.py: twins agreed to 1e-8 only).


@ti.func
def element_tension(length, rest_length, k_axial, is_string):
    """Linear law: T = k (L − L0), N; 0 for a slack string (``is_string`` true and
    L ≤ L0).  ``k_axial`` = EA/L0 (N/mm)."""
    t = k_axial * (length - rest_length)
    if is_string and t <= 0.0:
        t = 0.0
    return t


@ti.func
def law_params_at(law_params: ti.template(), e):
    """Row e of a (E, LAW_SLOTS) array of law parameters, as a vector."""
    return ti.Vector([law_params[e, j] for j in ti.static(range(LAW_SLOTS))])


@ti.func
def element_tension_and_stiffness(length, rest_length, k_axial, is_string, law, params):
    """(T, dT/dL) of an element (N, N/mm) with ``k_axial`` = EA/L0 following law
    kind ``law`` with ``params`` (a `LAW_SLOTS`-vector: `ti_tendon.physics.LAWS`):
    the one dispatch of the laws in kernels (twin of `ti_tendon.physics.element_law`)."""
    t = k_axial * (length - rest_length)
    dt = k_axial
    if law == TOE:
        t, dt = _toe_tension_and_stiffness(length, rest_length, k_axial, params[0], params[1])
    if is_string and t <= 0.0:
        t = 0.0
    return t, dt


@ti.func
def element_energy(length, rest_length, k_axial, is_string, law, params):
    """∫ T dL (N·mm) of an element following law kind ``law`` (as
    `element_tension_and_stiffness`): ½ k (L − L0)² for the linear law; 0 for a
    slack string."""
    s = length - rest_length
    e = 0.5 * k_axial * s * s
    if law == TOE:
        e = _toe_energy(length, rest_length, k_axial, params[0], params[1])
    if is_string and s <= 0.0:
        e = 0.0
    return e


@ti.func
def _toe_tension_and_stiffness(length, rest_length, k_axial, toe_strain, toe_shape):
    ea = k_axial * rest_length
    strain = length / rest_length - 1.0
    t = 0.0
    dt = k_axial
    if strain > toe_strain:
        t = ea * (toe_strain * (1.0 - ti.exp(-toe_shape)) / toe_shape + (strain - toe_strain))
    else:
        inside = ti.max(strain, 0.0) / ti.max(toe_strain, 1e-30)   # no 0/0 warning
        t = ea * toe_strain * (ti.exp(toe_shape * inside) - 1.0) / (
            toe_shape * ti.exp(toe_shape))
        dt = k_axial * ti.exp(toe_shape * (inside - 1.0))
    return t, dt


@ti.func
def _toe_energy(length, rest_length, k_axial, toe_strain, toe_shape):
    ea = k_axial * rest_length
    strain = (length - rest_length) / rest_length
    inside = ti.min(ti.max(strain, 0.0), toe_strain)
    c = ea * toe_strain / (toe_shape * ti.exp(toe_shape))
    e = rest_length * c * (toe_strain / toe_shape
                           * (ti.exp(toe_shape * inside / ti.max(toe_strain, 1e-30)) - 1.0)
                           - inside)
    over = ti.max(strain - toe_strain, 0.0)
    t_et = ea * toe_strain * (1.0 - ti.exp(-toe_shape)) / toe_shape
    return e + rest_length * (t_et * over + 0.5 * ea * over * over)


@ti.func
def element_stiffness(n, length, tension, k_axial, is_slack, slack_scale,
                      positive_geometric: ti.template()):
    """Packed stiffness ``k' n nᵀ + T/L (I − n nᵀ)`` (6 numbers, N/mm) of an element
    with unit direction n (vec3): k' = k, or slack_scale·k for a slack string."""
    t = tension
    if ti.static(positive_geometric):
        t = ti.max(tension, 0.0)
    k = k_axial
    if is_slack:
        k = slack_scale * k_axial
    kg = t / length
    km = k - kg
    return ti.Vector([km * n[0] * n[0] + kg, km * n[1] * n[1] + kg, km * n[2] * n[2] + kg,
                      km * n[0] * n[1], km * n[0] * n[2], km * n[1] * n[2]])


@ti.func
def unpack_sym3(p):
    """Packed symmetric (6 numbers, SYM3_SLOTS order) → mat3."""
    return mat3([[p[XX], p[XY], p[XZ]], [p[XY], p[YY], p[YZ]], [p[XZ], p[YZ], p[ZZ]]])


@ti.func
def solve_sym3(K, r):
    """K⁻¹ r for a symmetric positive definite mat3 K (adjugate, one division)."""
    c00 = K[1, 1] * K[2, 2] - K[1, 2] * K[1, 2]
    c01 = K[0, 2] * K[1, 2] - K[0, 1] * K[2, 2]
    c02 = K[0, 1] * K[1, 2] - K[0, 2] * K[1, 1]
    c11 = K[0, 0] * K[2, 2] - K[0, 2] * K[0, 2]
    c12 = K[0, 1] * K[0, 2] - K[0, 0] * K[1, 2]
    c22 = K[0, 0] * K[1, 1] - K[0, 1] * K[0, 1]
    inv_det = 1.0 / (K[0, 0] * c00 + K[0, 1] * c01 + K[0, 2] * c02)
    return vec3(c00 * r[0] + c01 * r[1] + c02 * r[2],
                c01 * r[0] + c11 * r[1] + c12 * r[2],
                c02 * r[0] + c12 * r[1] + c22 * r[2]) * inv_det


@ti.func
def solve_sym2(kxx, kyy, kxy, r):
    """The 2×2 symmetric positive definite solve [[kxx, kxy], [kxy, kyy]]⁻¹ r (vec2)."""
    inv_det = 1.0 / (kxx * kyy - kxy * kxy)
    return vec2(kyy * r[0] - kxy * r[1], kxx * r[1] - kxy * r[0]) * inv_det


@ti.func
def capsule_parameter(p, a, b):
    """t ∈ [0, 1] of the point of segment a–b closest to p."""
    ab = b - a
    return ti.math.clamp((p - a).dot(ab) / ab.dot(ab), 0.0, 1.0)


@ti.func
def bone_parameter(p, a, b, kind):
    """t of the axis point a + t (b − a) of an obstacle of ``kind`` closest to p
    (`ti_tendon.physics.bone_parameter`: clamped to [0, 1], unclamped for a
    cylinder; a zero axis, a sphere, gives 0)."""
    ab = b - a
    t = (p - a).dot(ab) / ti.max(ab.dot(ab), 1e-300)
    if kind != CYLINDER:
        t = ti.math.clamp(t, 0.0, 1.0)
    return t


@ti.func
def axis_unit(v):
    """v normalized; the zero vector for a zero axis (a sphere) instead of 0/0."""
    u = vec3(0.0)
    if v.norm() > 0.0:
        u = v.normalized()
    return u


@ti.func
def bone_axis(kind, p, q, a, b, r):
    """(a', b', t0, t1): the capsule standing for the obstacle of ``kind`` about
    a–b in the wrap of segment p → q, and the parameters on a–b of its ends
    (`ti_tendon.wrapping.bone_axis`; the one dispatch of the wrap)."""
    a2 = a
    b2 = b
    t0 = 0.0
    t1 = 1.0
    if kind == CYLINDER:
        ab = b - a
        ll = ab.dot(ab)
        tp = (p - a).dot(ab) / ll
        tq = (q - a).dot(ab) / ll
        m = CYLINDER_REACH + (r + (q - p).norm()) / ti.sqrt(ll)
        t0 = ti.min(tp, tq) - m
        t1 = ti.max(tp, tq) + m
        a2 = a + t0 * ab
        b2 = a + t1 * ab
    elif kind == SPHERE:
        b2 = a
    return a2, b2, t0, t1


@ti.func
def capsule_surface_point(p, a, b, radius):
    """Closest point of the capsule's surface to p (p itself when on the axis)."""
    q = a + capsule_parameter(p, a, b) * (b - a)
    d = p - q
    dist = d.norm()
    out = p
    if dist > 1e-12 * radius:
        out = q + d * (radius / dist)
    return out


@ti.func
def lever_weights(t):
    """Shares (1 − t, t) of a force on a bone's axis at parameter t for its end nodes."""
    return vec2(1.0 - t, t)


@ti.func
def segment_axis_parameters(p, q, a, b):
    """(s, t) of the closest points of segments p–q and a–b (parallel: s = 0)."""
    d1 = q - p
    d2 = b - a
    r = p - a
    aa = d1.dot(d1)
    e = d2.dot(d2)
    f = d2.dot(r)
    s = 0.0
    t = 0.0
    if e <= 0.0:   # a point axis (a sphere): the segment's point nearest a
        if aa > 1e-30:
            s = ti.math.clamp(-d1.dot(r) / aa, 0.0, 1.0)
    elif aa <= 1e-30:
        t = ti.math.clamp(f / e, 0.0, 1.0)
    else:
        c = d1.dot(r)
        bb = d1.dot(d2)
        denom = aa * e - bb * bb
        if denom > 1e-12 * aa * e:
            s = ti.math.clamp((bb * f - c * e) / denom, 0.0, 1.0)
        t = (bb * s + f) / e
        if t < 0.0:
            t = 0.0
            s = ti.math.clamp(-c / aa, 0.0, 1.0)
        elif t > 1.0:
            t = 1.0
            s = ti.math.clamp((bb - c) / aa, 0.0, 1.0)
    return s, t


@ti.func
def _wrap_around(p, q, origin, u, r, cylinder, side_in):
    """(length, dir_p, dir_q, wraps, straight_p, straight_q) of the shortest
    path p → q around the infinite cylinder through ``origin`` along ``u`` or
    the sphere centred at ``origin`` (`ti_tendon.wrapping._wrap_around`);
    straight_p, straight_q: the lengths of its straight ends (mm); ``side_in``
    ±1 holds a cylinder wrap to that sense of rotation about ``u`` (0: the
    shorter way)."""
    d = q - p
    chord = d.norm()
    length = chord
    dir_p = d / ti.max(chord, 1e-300)
    dir_q = -dir_p
    wraps = False
    straight_p = chord
    straight_q = chord
    pp = p - origin
    qp = q - origin
    zp = 0.0
    dz = 0.0
    ax = u
    if cylinder:
        zp = pp.dot(ax)
        dz = qp.dot(ax) - zp
        pp = pp - zp * ax
        qp = qp - (zp + dz) * ax
    else:
        ax = pp.cross(qp)
        if ax.norm() <= 1e-12 * pp.norm() * qp.norm():
            ax = pp.cross(vec3(1.0, 0.0, 0.0))
            if ax.norm() < 1e-6 * pp.norm():
                ax = pp.cross(vec3(0.0, 1.0, 0.0))
        ax = ax.normalized()
    e1 = pp / ti.max(pp.norm(), 1e-300)
    e2 = ax.cross(e1)
    P = vec2(pp.dot(e1), pp.dot(e2))
    Q = vec2(qp.dot(e1), qp.dot(e2))
    rp = ti.max(P.norm(), r)
    rq = ti.max(Q.norm(), r)
    lp = ti.sqrt(rp * rp - r * r)
    lq = ti.sqrt(rq * rq - r * r)
    gp = ti.atan2(lp, r)   # (not acos(r/ρ): ill-conditioned at the surface, see the twin)
    gq = ti.atan2(lq, r)
    delta = ti.atan2(P[0] * Q[1] - P[1] * Q[0], P.dot(Q))
    if cylinder and side_in * delta < 0.0 and ti.abs(delta) > HOLD_ANGLE:
        delta += side_in * 2.0 * ti.math.pi   # (see the twin)
    theta = ti.abs(delta) - gp - gq
    if theta > 0.0:
        wraps = True
        side = 1.0
        if delta < 0.0:
            side = -1.0
        phip = ti.atan2(P[1], P[0])
        tp = phip + side * gp
        tq = phip + delta - side * gq
        H = lp + r * theta + lq
        length = ti.sqrt(H * H + dz * dz)
        # the straight ends run along the circle's tangents at the tangent
        # points (exact for any lp, also an end on the surface; see the twin)
        hp = vec2(-ti.sin(tp), ti.cos(tp)) * side
        hq = vec2(-ti.sin(tq), ti.cos(tq)) * (-side)
        dir_p = (H * (hp[0] * e1 + hp[1] * e2) + dz * ax) / length
        dir_q = (H * (hq[0] * e1 + hq[1] * e2) - dz * ax) / length
        straight_p = lp * length / H
        straight_q = lq * length / H
    return length, dir_p, dir_q, wraps, straight_p, straight_q


@ti.func
def _rim_basis(u):
    """Two unit vectors spanning the plane ⟂ u (the rim circle's plane)."""
    e1 = u.cross(vec3(1.0, 0.0, 0.0))
    if e1.norm() < 0.5:
        e1 = u.cross(vec3(0.0, 1.0, 0.0))
    e1 = e1.normalized()
    return e1, u.cross(e1)


@ti.func
def _rim_crossing(pc, ps, a, u, end, r, side_c, guess, warm):
    """(c, φ): the point c = c(φ) on the rim circle (centre ``end``, axis u,
    radius r) where the path pc → c (on the cylinder through a, held to
    ``side_c``) → ps (on the end sphere) is shortest
    (`ti_tendon.wrapping._capsule_wrap`): a coarse scan round the chord's
    middle, golden section between the best point's neighbours, then secant
    steps on the exact slope.  ``warm``: first the secant alone from the angle
    ``guess`` (`CROSSING_WARM`); the full search only where it does not end
    at a minimum inside the scan's bracket."""
    e1, e2 = _rim_basis(u)
    mid = 0.5 * (pc + ps) - end
    half = ti.min(ti.math.pi, (ps - pc).norm() / r + CROSSING_MARGIN)
    centre = ti.atan2(mid.dot(e2), mid.dot(e1))
    g = 0.5 * (ti.sqrt(5.0) - 1.0)
    n_golden = CROSSING_SCAN + 2 + CROSSING_STEPS
    phi = 0.0
    found = 0
    for attempt in range(2):   # 0: warm (if asked), 1: the full search (if needed)
        if found == 0 and (attempt == 1 or warm != 0):
            lo = centre - half
            hi = centre + half
            step = (hi - lo) / (CROSSING_SCAN - 1)
            best = 0
            f_best = 0.0
            x1 = 0.0
            x2 = 0.0
            f1 = 0.0
            f2 = 0.0
            # a coarse scan, then golden section between the best point's
            # neighbours; one evaluation per step (one call site: Taichi
            # inlines every call, and each costs compile time)
            lo_scan = lo
            hi_scan = hi
            phi_g = guess
            window = CROSSING_WARM
            k0 = n_golden
            if attempt == 1:
                window = CROSSING_POLISH
                k0 = 0
            x0 = 0.0
            s0 = 0.0
            xs = 0.0
            phi_sec = 0.0
            left = 0   # the secant left phi_g ± window: phi_g stands
            ends = 0   # the secant ended at a minimum (converged, slope rising)
            # then secant steps on the slope from the golden section's point
            # (`ti_tendon.wrapping._secant_crossing`)
            for k in range(k0, n_golden + 2 + CROSSING_SECANT):
                at = lo + k * step
                j = k - CROSSING_SCAN
                js = k - n_golden
                if js == 0:
                    if attempt == 1:
                        phi_g = 0.5 * (lo + hi)
                    lo_scan = phi_g - window
                    hi_scan = phi_g + window
                    at = phi_g - CROSSING_SECANT_BASE
                elif js == 1:
                    at = phi_g + CROSSING_SECANT_BASE
                elif js >= 2:
                    at = xs
                if j == 0:   # the scan is done: bracket its best point
                    lo0 = lo
                    lo = lo0 + ti.max(best - 1, 0) * step
                    hi = lo0 + ti.min(best + 1, CROSSING_SCAN - 1) * step
                    x1 = hi - g * (hi - lo)
                    x2 = lo + g * (hi - lo)
                    at = x1
                elif j == 1 and js < 0:
                    at = x2
                elif j >= 2 and js < 0:
                    if f1 <= f2:
                        hi = x2
                        x2 = x1
                        f2 = f1
                        x1 = hi - g * (hi - lo)
                        at = x1
                    else:
                        lo = x1
                        x1 = x2
                        f1 = f2
                        x2 = lo + g * (hi - lo)
                        at = x2
                f, slope = _through(pc, ps, a, u, end, e1, e2, r, at, side_c)
                if js >= 0:
                    phi_sec = at
                    if js >= 1 and js <= CROSSING_SECANT:
                        if slope == s0:
                            ends = 1
                            break          # a flat slope: this point
                        rising = (slope - s0) / (at - x0) > 0.0
                        xs = at - slope * (at - x0) / (slope - s0)
                        if xs < lo_scan or xs > hi_scan:
                            left = 1
                            break
                        if ti.abs(xs - at) <= CROSSING_DONE:
                            phi_sec = xs   # converged: no more evaluations
                            ends = ti.select(rising, 1, 0)
                            break
                    x0 = at
                    s0 = slope
                elif j < 0:
                    if k == 0 or f < f_best:
                        best = k
                        f_best = f
                elif at == x1:
                    f1 = f
                else:
                    f2 = f
            if attempt == 1:
                phi = phi_sec
                if left != 0:
                    phi = phi_g
                found = 1
            elif ends != 0 and left == 0 and phi_sec >= lo and phi_sec <= hi:
                phi = phi_sec
                found = 1
    return end + r * (ti.cos(phi) * e1 + ti.sin(phi) * e2), phi


@ti.func
def _capsule_wrap(p, q, a, b, r, side, guess, guess_rim):
    """(kind, end, c, lever, φ, rim) of the shortest path p → q around capsule
    a–b (`ti_tendon.wrapping._capsule_wrap`): kind 0 the chord, 1 on the
    cylinder, 2 on the end sphere at ``end``, 3 across the rim at c (p → c on
    the cylinder, c → q on the sphere), 4 the other way (p → c on the sphere);
    φ, rim: the crossing's angle and rim (`RIM_AT_A`/`RIM_AT_B`; `RIM_NONE`
    for kinds 0–2).  ``guess``, ``guess_rim``: a crossing found before, where
    the search starts if it is on the same rim."""
    s, t = segment_axis_parameters(p, q, a, b)
    ax = b - a
    axl = ax.norm()
    u = ax / ti.max(axl, 1e-300)   # (a zero axis: a sphere, `bone_axis`; u = 0)
    kind = 0
    end = a
    c = vec3(0.0)
    lever = t
    phi = 0.0
    rim = RIM_NONE
    gap = (p + s * (q - p) - (a + t * ax)).norm()
    if side != 0.0 or (gap < r and not (gap >= r * (1.0 - END_TOUCH) and (s <= 0.0 or s >= 1.0))):
        lc, dpc, dqc, wc, spc, sqc = _wrap_around(p, q, a, u, r, True, side)
        wc = wc and axl > 0.0   # (a sphere: no cylinder)
        z0 = (p - a).dot(u)
        z1 = (q - a).dot(u)
        if wc:
            z0 = (p + spc * dpc - a).dot(u)
            z1 = (q + sqc * dqc - a).dot(u)
        if wc and ti.min(z0, z1) >= 0.0 and ti.max(z0, z1) <= axl:
            kind = 1
            lever = ti.math.clamp(0.5 * (z0 + z1) / axl, 0.0, 1.0)
        else:
            out = -u
            lever = 0.0
            at = RIM_AT_A
            if ti.max(z0, z1) - axl >= -ti.min(z0, z1):
                end = b
                out = u
                lever = 1.0
                at = RIM_AT_B
            ls, dps, dqs, ws, sps, sqs = _wrap_around(p, q, end, u, r, False, 0.0)
            if ws and (p + sps * dps - end).dot(out) >= 0.0 and (
                    q + sqs * dqs - end).dot(out) >= 0.0:
                kind = 2
            elif wc or ws:
                swap = (p - end).dot(out) > (q - end).dot(out)
                pc = p
                ps = q
                kind = 3
                side_c = side   # the held sense, p → q: from q the cylinder runs backwards
                if swap:
                    pc = q
                    ps = p
                    kind = 4
                    side_c = -side
                rim = at
                c, phi = _rim_crossing(pc, ps, a, u, end, r, side_c, guess,
                                       ti.select(guess_rim == rim, 1, 0))
    return kind, end, c, lever, phi, rim


@ti.func
def _through(pc, ps, a, u, end, e1, e2, r, phi, side):
    """(length, d/dφ of it) of the path pc → rim point c(φ) (cylinder) → ps
    (sphere); the slope −(dir_q₁ + dir_p₂) · dc/dφ (`wrapping._crossing_slope`)."""
    c = end + r * (ti.cos(phi) * e1 + ti.sin(phi) * e2)
    l1, d1, d2, w1, s1, s2 = _wrap_around(pc, c, a, u, r, True, side)
    l2, d3, d4, w2, s3, s4 = _wrap_around(c, ps, end, u, r, False, 0.0)
    return l1 + l2, -(d2 + d3).dot(r * (-ti.sin(phi) * e1 + ti.cos(phi) * e2))


@ti.func
def _pieces(p, q, a, b, radius, side, guess, guess_rim):
    """The (up to two) primitives of `wrapped_segment`'s path: (kind, c, first
    origin, first is cylinder, second origin, second is cylinder, lever, φ,
    rim), the first from p to c (to q unless kind ≥ 3), the second from c to
    q; φ, rim and the guess as in `_capsule_wrap`."""
    kind, end, c, lever, phi, rim = _capsule_wrap(p, q, a, b, radius, side, guess, guess_rim)
    o1 = a
    o2 = end
    cyl1 = kind == 1 or kind == 3
    if kind == 2 or kind == 4:
        o1 = end
        o2 = a
    if kind <= 2:
        c = q
    return kind, c, o1, cyl1, o2, kind == 4, lever, phi, rim


@ti.func
def wrapped_segment(p, q, a, b, radius):
    """(length, dir_p, dir_q, lever_t, wraps, straight_p, straight_q) of the
    shortest path of segment p → q around capsule a–b
    (`ti_tendon.wrapping.wrapped_segment`); straight_p, straight_q: the lengths
    of its straight ends, p and q to their tangent points (mm)."""
    length, dir_p, dir_q, lever, wraps, straight_p, straight_q, phi, rim = wrapped_segment_side(
        p, q, a, b, radius, 0.0, 0.0, RIM_NONE)
    return length, dir_p, dir_q, lever, wraps, straight_p, straight_q


@ti.func
def wrapped_segment_side(p, q, a, b, radius, side, guess, guess_rim):
    """`wrapped_segment` held to one side of the bone: ``side`` ±1 the sense of
    rotation about the axis a → b on its cylinder (0: the shorter way round);
    ``guess``, ``guess_rim``: the rim crossing this piece had before (its
    angle and rim, `RIM_NONE`: none), where the crossing's search starts.
    Returns `wrapped_segment`'s values and the crossing's (φ, rim)."""
    kind, c, o1, cyl1, o2, cyl2, lever, phi, rim = _pieces(p, q, a, b, radius, side, guess,
                                                           guess_rim)
    u = axis_unit(b - a)
    d = q - p
    length = d.norm()   # the chord (most calls: a chord that misses the capsule)
    dir_p = d / length
    dir_q = -dir_p
    straight_p = length
    straight_q = length
    if kind > 0:
        length, dir_p, dir_q, w1, straight_p, straight_q = _wrap_around(p, c, o1, u, radius,
                                                                        cyl1, side)
    wraps = kind > 0
    if kind >= 3:
        l2, d3, d4, w2, s3, s4 = _wrap_around(c, q, o2, u, radius, cyl2, side)
        length += l2
        dir_q = d4
        straight_q = s4
    return length, dir_p, dir_q, lever, wraps, straight_p, straight_q, phi, rim


@ti.func
def _point_around(p, q, origin, u, r, cylinder, s):
    """The point at length s along `_wrap_around`'s path from p to q."""
    length, dir_p, dir_q, wraps, straight_p, straight_q = _wrap_around(p, q, origin, u, r,
                                                                        cylinder, 0.0)
    point = p + s * dir_p
    if wraps and s > straight_p:
        if s >= length - straight_q:
            point = q + (length - s) * dir_q
        else:
            tangent_p = p + straight_p * dir_p
            ax = u
            rho = tangent_p - origin - (tangent_p - origin).dot(ax) * ax
            if not cylinder:
                rho = tangent_p - origin
                ax = rho.cross(dir_p).normalized()
            rad = rho.norm()
            w = ax.cross(rho) / rad
            arc = s - straight_p
            psi = dir_p.dot(w) * arc / rad
            point = (tangent_p - rho + dir_p.dot(ax) * arc * ax + ti.cos(psi) * rho
                     + ti.sin(psi) * rad * w)
    return point


@ti.func
def wrapped_segment_point(p, q, a, b, radius, frac):
    """The point ``frac`` of the way (by length) along `wrapped_segment`'s path
    from p to q (`ti_tendon.wrapping.wrapped_segment_point`)."""
    kind, c, o1, cyl1, o2, cyl2, lever, phi, rim = _pieces(p, q, a, b, radius, 0.0, 0.0,
                                                           RIM_NONE)
    u = axis_unit(b - a)
    point = p + frac * (q - p)
    if kind > 0:
        l1, d1, d2, w1, s1, s2 = _wrap_around(p, c, o1, u, radius, cyl1, 0.0)
        l2 = 0.0
        if kind >= 3:
            l2, d3, d4, w2, s3, s4 = _wrap_around(c, q, o2, u, radius, cyl2, 0.0)
        s = frac * (l1 + l2)
        start = p
        stop = c
        origin = o1
        cyl = cyl1
        if s > l1:   # on the second piece
            start = c
            stop = q
            origin = o2
            cyl = cyl2
            s -= l1
        point = _point_around(start, stop, origin, u, radius, cyl, s)
    return point

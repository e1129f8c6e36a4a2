"""``ti.func`` twins of `ti_tendon.physics`: the element law, stiffness, capsule
geometry and lever rule, for use inside Taichi kernels (the package's own and
users').  Units: mm, N, MPa.  Each function is tested against its NumPy twin on
random inputs (tests/test_physics.py); see `ti_tendon.physics` for the
mechanics and the conventions (packed symmetric slots, slack scale).
"""
import taichi as ti

from ..physics import (BONE, LINEAR, ROD, STRING, TOE, TOE_SHAPE, TOE_STRAIN,  # noqa: F401
                       XX, XY, XZ, YY, YZ, ZZ)  # named constants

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
def element_tension_and_stiffness(length, rest_length, k_axial, is_string, toe_strain,
                                  toe_shape):
    """(T, dT/dL) of an element (N, N/mm) with ``k_axial`` = EA/L0: the linear law,
    or the toe law where ``toe_strain`` > 0 (`ti_tendon.physics`)."""
    t = k_axial * (length - rest_length)
    dt = k_axial
    if toe_strain > 0.0:
        ea = k_axial * rest_length
        strain = length / rest_length - 1.0
        if strain > toe_strain:
            t = ea * (toe_strain * (1.0 - ti.exp(-toe_shape)) / toe_shape
                      + (strain - toe_strain))
        else:
            inside = ti.max(strain, 0.0) / ti.max(toe_strain, 1e-30)   # no 0/0 warning
            t = ea * toe_strain * (ti.exp(toe_shape * inside) - 1.0) / (
                toe_shape * ti.exp(toe_shape))
            dt = k_axial * ti.exp(toe_shape * (inside - 1.0))
    if is_string and t <= 0.0:
        t = 0.0
    return t, dt


@ti.func
def element_energy(length, rest_length, k_axial, is_string, toe_strain, toe_shape):
    """∫ T dL (N·mm): ½ k (L − L0)² for the linear law; 0 for a slack string."""
    s = length - rest_length
    e = 0.5 * k_axial * s * s
    if toe_strain > 0.0:
        ea = k_axial * rest_length
        strain = s / rest_length
        inside = ti.min(ti.max(strain, 0.0), toe_strain)
        c = ea * toe_strain / (toe_shape * ti.exp(toe_shape))
        e = rest_length * c * (toe_strain / toe_shape
                               * (ti.exp(toe_shape * inside / ti.max(toe_strain, 1e-30))
                                  - 1.0) - inside)
        over = ti.max(strain - toe_strain, 0.0)
        t_et = ea * toe_strain * (1.0 - ti.exp(-toe_shape)) / toe_shape
        e += rest_length * (t_et * over + 0.5 * ea * over * over)
    if is_string and s <= 0.0:
        e = 0.0
    return e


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
    if aa <= 1e-30:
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
def wrapped_segment(p, q, a, b, radius):
    """(length, dir_p, dir_q, lever_t, wraps, straight_p, straight_q) of the
    shortest path of segment p → q around capsule a–b
    (`ti_tendon.physics.wrapped_segment`); straight_p, straight_q: the lengths
    of its straight ends, p and q to their tangent points (mm)."""
    r = radius
    d = q - p
    chord = d.norm()
    s, t = segment_axis_parameters(p, q, a, b)
    ax = b - a
    axl = ax.norm()
    length = chord
    dir_p = d / chord
    dir_q = -d / chord
    lever = t
    wraps = False
    straight_p = chord
    straight_q = chord
    if (p + s * d - (a + t * ax)).norm() < r:
        wraps = True
        u = ax / axl
        origin = a
        pp = vec3(0.0)
        qp = vec3(0.0)
        zp = 0.0
        dz = 0.0
        on_cylinder = t > 0.0 and t < 1.0
        if on_cylinder:
            zp = (p - a).dot(u)
            zq = (q - a).dot(u)
            pp = p - a - zp * u
            qp = q - a - zq * u
            dz = zq - zp
        else:
            if t >= 1.0:
                origin = b
            pp = p - origin
            qp = q - origin
            u = pp.cross(qp)
            if u.norm() <= 1e-12 * pp.norm() * qp.norm():
                u = pp.cross(vec3(1.0, 0.0, 0.0))
                if u.norm() < 1e-6 * pp.norm():
                    u = pp.cross(vec3(0.0, 1.0, 0.0))
            u = u.normalized()
        e1 = pp / ti.max(pp.norm(), 1e-300)
        e2 = u.cross(e1)
        P = vec2(pp.dot(e1), pp.dot(e2))
        Q = vec2(qp.dot(e1), qp.dot(e2))
        rp = ti.max(P.norm(), r)
        rq = ti.max(Q.norm(), r)
        lp = ti.sqrt(rp * rp - r * r)
        lq = ti.sqrt(rq * rq - r * r)
        gp = ti.acos(ti.min(r / rp, 1.0))
        gq = ti.acos(ti.min(r / rq, 1.0))
        delta = ti.atan2(P[0] * Q[1] - P[1] * Q[0], P.dot(Q))
        theta = ti.abs(delta) - gp - gq
        side = 1.0
        if delta < 0.0:
            side = -1.0
        phip = ti.atan2(P[1], P[0])
        tp = phip + side * gp
        tq = phip + delta - side * gq
        H = lp + r * theta + lq
        if theta <= 0.0:  # the chord misses the circle after all (rounding): straight
            wraps = False
        else:
            length = ti.sqrt(H * H + dz * dz)
            hp = vec2(-P[1], P[0]) * (side / rp)
            if lp > 1e-12:
                hp = (vec2(r * ti.cos(tp), r * ti.sin(tp)) - P) / lp
            hq = vec2(-Q[1], Q[0]) * (-side / rq)
            if lq > 1e-12:
                hq = (vec2(r * ti.cos(tq), r * ti.sin(tq)) - Q) / lq
            dir_p = (H * (hp[0] * e1 + hp[1] * e2) + dz * u) / length
            dir_q = (H * (hq[0] * e1 + hq[1] * e2) - dz * u) / length
            straight_p = lp * length / H
            straight_q = lq * length / H
            if on_cylinder:
                zmid = zp + dz * (lp + 0.5 * r * theta) / H
                lever = ti.math.clamp(zmid / axl, 0.0, 1.0)
    return length, dir_p, dir_q, lever, wraps, straight_p, straight_q

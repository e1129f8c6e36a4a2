"""The physics, written once (NumPy): element law, stiffness, capsule geometry, lever rule.

Units: mm, N, MPa (N/mm²).  Every function here is vectorised over leading
axes.  The Taichi kernels use ``ti.func`` twins of these functions
(`ti_tendon.kernels.physics`), each tested against its NumPy twin on random
inputs (tests/test_physics.py); the SciPy reference, the finger's draping, the
inference's tangent stiffness and the tests call this module.

Element law.  An element of axial stiffness ``k = E·A / L0`` (N/mm) between two
nodes at distance ``L`` carries the tension ``T = k (L − L0)``; a *string* is
tension-only (``T = 0`` when ``L ≤ L0``, slack), a *rod* or *bone* is
two-sided.  Its potential energy is ``½ k (L − L0)²`` while it carries load.
The stiffness of the element (the Hessian of its energy with respect to one
end node) is the material plus geometric term

    K = k n nᵀ + T/L (I − n nᵀ),      n = (x_b − x_a)/L,

(zero for a slack string).  Solvers modify it in two documented ways:
``slack_scale`` keeps a fraction of ``k n nᵀ`` on slack strings (the
relaxation keeps all of it, so its step never over-shoots a string that
tightens; Newton keeps a shrinking fraction, its continuation), and
``positive_geometric`` drops a negative geometric term (a rod in
compression) so a block stays positive semi-definite.

Tendon laws.  A string follows the *linear* law above or the *toe* law of
real tendon (`LAWS`): the stress–strain curve of tendon starts with a
compliant, exponential "toe" region while crimped collagen fibres straighten,
up to a strain of about 2–3 % (Butler, Grood, Noyes & Zernicke 1978, Exerc.
Sport Sci. Rev. 6:125; Maganaris & Paul 1999, J. Physiol. 521:307 in vivo), and
is linear beyond it.  We use the exponential toe of Thelen (2003, J. Biomech.
Eng. 125:70, shape factor k = 3), joined C¹ to the string's linear modulus at
the toe strain ε_t (default 3 %):

    T(ε) = EA ε_t (e^{kε/ε_t} − 1) / (k e^k)          0 < ε ≤ ε_t
    T(ε) = T(ε_t) + EA (ε − ε_t)                       ε > ε_t,
    T(ε_t) = EA ε_t (1 − e^{−k}) / k,                  ε = L/L0 − 1,

so dT/dε rises from EA e^{−k} (5 % of EA) to EA at ε_t and the toe law is the
more compliant one everywhere (T_toe(ε) < EA ε).  Both laws are monotone in
L, so a network of tension-only strings keeps a convex energy.  An element's
``toe_strain`` is 0 for the linear law.

Packed symmetric 3×3 blocks are stored as 6 numbers in the slot order
`SYM3_SLOTS` = (xx, yy, zz, xy, xz, yz).

Capsule.  A bone is the set of points within ``r`` of the segment a–b.  The
closest point of the axis to p is ``a + t (b − a)`` with
``t = clamp((p − a)·(b − a)/|b − a|², 0, 1)``.  A force ``f`` applied to the
axis at parameter ``t`` goes to the bone's end nodes by the lever rule:
``(1 − t) f`` to a and ``t f`` to b (same resultant and moment about the axis
point).
"""
from __future__ import annotations

import numpy as np

# element kinds (Model.kind)
STRING, ROD, BONE = 0, 1, 2
KIND_NAMES = {STRING: "string", ROD: "rod", BONE: "bone"}

# tendon laws (per string); toe defaults: Thelen 2003 shape, toe up to 3 % strain
LINEAR, TOE = 0, 1
LAWS = {"linear": LINEAR, "toe": TOE}
TOE_STRAIN = 0.03
TOE_SHAPE = 3.0

# packed symmetric 3×3 slots
XX, YY, ZZ, XY, XZ, YZ = range(6)
SYM3_SLOTS = ("xx", "yy", "zz", "xy", "xz", "yz")


def tension_only(kind) -> np.ndarray:
    """True where the element kind is a tension-only string."""
    return np.asarray(kind) == STRING


def element_tension(length, rest_length, ea, is_string, toe_strain=0.0,
                    toe_shape=TOE_SHAPE) -> np.ndarray:
    """Axial force T (N) of elements of length L (mm), rest length L0 (mm) and
    E·A (N): ``EA/L0 · (L − L0)``, zero for a slack string (negative = compression);
    the toe law where ``toe_strain`` > 0 (see the module)."""
    return element_tension_and_stiffness(length, rest_length, ea, is_string, toe_strain,
                                         toe_shape)[0]


def element_tension_and_stiffness(length, rest_length, ea, is_string, toe_strain=0.0,
                                  toe_shape=TOE_SHAPE):
    """(T, dT/dL): the tension (N) and the axial tangent stiffness (N/mm) of each
    element; dT/dL = EA/L0 for the linear law (also when slack: the material
    stiffness a solver may keep, see `element_stiffness`)."""
    length, rest_length, ea = (np.asarray(a, float) for a in (length, rest_length, ea))
    toe_strain = np.asarray(toe_strain, float)
    k = np.asarray(toe_shape, float)
    strain = length / rest_length - 1.0
    linear_t = ea * strain
    t, dt = linear_t, ea / rest_length + 0.0 * strain
    if np.any(toe_strain > 0):
        et = np.where(toe_strain > 0, toe_strain, 1.0)
        inside = np.minimum(np.maximum(strain, 0.0), et)
        toe_t = ea * et * np.expm1(k * inside / et) / (k * np.exp(k))
        toe_dt = ea * np.exp(k * (inside / et - 1.0)) / rest_length
        beyond = strain > et
        toe_t = np.where(beyond, ea * et * -np.expm1(-k) / k + ea * (strain - et), toe_t)
        toe_dt = np.where(beyond, ea / rest_length, toe_dt)
        toe = toe_strain > 0
        t = np.where(toe, toe_t, t)
        dt = np.where(toe, toe_dt, dt)
    return np.where(np.asarray(is_string) & (t <= 0.0), 0.0, t), dt


def element_energy(length, rest_length, ea, is_string, toe_strain=0.0,
                   toe_shape=TOE_SHAPE) -> np.ndarray:
    """Strain energy ∫ T dL (N·mm) of each element: ½ k (L − L0)² for the
    linear law; 0 for a slack string."""
    length, rest_length, ea = (np.asarray(a, float) for a in (length, rest_length, ea))
    stretch = length - rest_length
    active = ~np.asarray(is_string) | (stretch > 0.0)
    energy = 0.5 * ea / rest_length * stretch ** 2
    toe_strain = np.asarray(toe_strain, float)
    if np.any(toe_strain > 0):
        k = np.asarray(toe_shape, float)
        et = np.where(toe_strain > 0, toe_strain, 1.0)
        strain = stretch / rest_length
        inside = np.minimum(np.maximum(strain, 0.0), et)
        c = ea * et / (k * np.exp(k))
        toe_w = rest_length * c * (et / k * np.expm1(k * inside / et) - inside)
        t_et = ea * et * -np.expm1(-k) / k
        over = np.maximum(strain - et, 0.0)
        toe_w = toe_w + rest_length * (t_et * over + 0.5 * ea * over ** 2)
        energy = np.where(toe_strain > 0, toe_w, energy)
    return np.where(active, energy, 0.0)


def element_stiffness(direction, length, tension, k_axial, is_slack=False,
                      slack_scale: float = 0.0, positive_geometric: bool = False) -> np.ndarray:
    """Stiffness blocks (..., 3, 3), N/mm: ``k' n nᵀ + T/L (I − n nᵀ)``.

    ``direction`` (..., 3) unit vectors a→b, ``length`` (...) mm, ``tension``
    (...) N, ``k_axial`` (...) = EA/L0 in N/mm.  ``k' = k`` for a loaded
    element and ``slack_scale · k`` for a slack string (``is_slack``);
    ``positive_geometric`` uses max(T, 0) in the geometric term.
    """
    n = np.asarray(direction, float)
    t = np.asarray(tension, float)
    if positive_geometric:
        t = np.maximum(t, 0.0)
    k = np.where(is_slack, slack_scale, 1.0) * np.asarray(k_axial, float)
    nn = n[..., :, None] * n[..., None, :]
    kg = (t / np.asarray(length, float))[..., None, None]
    return k[..., None, None] * nn + kg * (np.eye(3) - nn)


def pack_sym3(m) -> np.ndarray:
    """(..., 3, 3) symmetric → (..., 6) in `SYM3_SLOTS` order."""
    m = np.asarray(m)
    return np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2],
                     m[..., 0, 1], m[..., 0, 2], m[..., 1, 2]], axis=-1)


def unpack_sym3(p) -> np.ndarray:
    """(..., 6) in `SYM3_SLOTS` order → (..., 3, 3) symmetric."""
    p = np.asarray(p)
    rows = [[p[..., XX], p[..., XY], p[..., XZ]],
            [p[..., XY], p[..., YY], p[..., YZ]],
            [p[..., XZ], p[..., YZ], p[..., ZZ]]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def capsule_parameter(p, a, b) -> np.ndarray:
    """Parameter t ∈ [0, 1] of the point of segment a–b closest to p (…, 3)."""
    p, a, b = map(np.asarray, (p, a, b))
    ab = b - a
    return np.clip(np.sum((p - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)


def capsule_closest_point(p, a, b):
    """(q, t): the point q of the axis a–b closest to p, and its parameter t."""
    t = capsule_parameter(p, a, b)
    a, b = np.asarray(a), np.asarray(b)
    return a + t[..., None] * (b - a), t


def capsule_surface_point(p, a, b, radius):
    """(s, n, dist): the point s of the capsule surface closest to p, the outward
    unit normal n there, and p's distance from the axis (mm).  A point on the
    axis has no normal (n = 0, s = p)."""
    q, _ = capsule_closest_point(p, a, b)
    d = np.asarray(p) - q
    dist = np.linalg.norm(d, axis=-1)
    safe = dist > 1e-12 * np.asarray(radius)
    n = np.where(safe[..., None], d / np.where(safe, dist, 1.0)[..., None], 0.0)
    s = np.where(safe[..., None], q + n * np.asarray(radius)[..., None], p)
    return s, n, dist


def lever_rule(force, t):
    """Shares ``((1 − t) f, t f)`` of a force f applied to a bone's axis at
    parameter t, for its first and second end node."""
    force, t = np.asarray(force), np.asarray(t)[..., None]
    return (1.0 - t) * force, t * force


# --- a string segment wrapped around a capsule (issue 10) -----------------------------
def segment_axis_parameters(p, q, a, b):
    """(s, t): parameters of the closest points of segments p–q and a–b (each in
    [0, 1]; parallel segments: s = 0).  One pair of segments (3-vectors)."""
    d1, d2, r = q - p, b - a, p - a
    aa, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if aa <= 1e-30:
        return 0.0, float(np.clip(f / e, 0.0, 1.0))
    c, bb = d1 @ r, d1 @ d2
    denom = aa * e - bb * bb
    s = float(np.clip((bb * f - c * e) / denom, 0.0, 1.0)) if denom > 1e-12 * aa * e else 0.0
    t = (bb * s + f) / e
    if t < 0.0:
        t, s = 0.0, float(np.clip(-c / aa, 0.0, 1.0))
    elif t > 1.0:
        t, s = 1.0, float(np.clip((bb - c) / aa, 0.0, 1.0))
    return s, float(t)


def _wrap_around(p, q, origin, u, r, cylinder, side_in=0):
    """The shortest path p → q around one primitive of radius r: the infinite
    cylinder with axis through ``origin`` along unit ``u`` (``cylinder`` true) or
    the sphere centred at ``origin``.  Both ends outside (an end inside counts as
    on the surface).  Returns ``(length, dir_p, dir_q, tangent_p, tangent_q,
    wraps)``; a chord that misses the primitive is the path (wraps False)."""
    d = q - p
    chord = float(np.linalg.norm(d))
    straight = (chord, d / max(chord, 1e-300), -d / max(chord, 1e-300), p, q, False)
    if cylinder:
        zp, zq = (p - origin) @ u, (q - origin) @ u
        pp, qp = p - origin - zp * u, q - origin - zq * u
        dz = zq - zp
    else:
        pp, qp = p - origin, q - origin
        u = np.cross(pp, qp)
        if np.linalg.norm(u) <= 1e-12 * np.linalg.norm(pp) * np.linalg.norm(qp):
            u = np.cross(pp, [1.0, 0.0, 0.0])
            if np.linalg.norm(u) < 1e-6 * np.linalg.norm(pp):
                u = np.cross(pp, [0.0, 1.0, 0.0])
        u = u / np.linalg.norm(u)
        zp, dz = 0.0, 0.0
    e1 = pp / max(float(np.linalg.norm(pp)), 1e-300)
    e2 = np.cross(u, e1)
    P = np.array([pp @ e1, pp @ e2])
    Q = np.array([qp @ e1, qp @ e2])
    rp, rq = max(float(np.linalg.norm(P)), r), max(float(np.linalg.norm(Q)), r)
    lp, lq = np.sqrt(rp * rp - r * r), np.sqrt(rq * rq - r * r)
    # the tangent half-angles, atan2(l, r): acos(r/ρ) loses half the digits for
    # an end near the surface (its slope is 1/γ), ~1e-8 mm of noise in the length
    gp, gq = np.arctan2(lp, r), np.arctan2(lq, r)
    # round the axis the short way, from P's angle by Δ to Q's; the chord cuts
    # the circle when |Δ| exceeds the two tangent half-angles (else straight)
    delta = float(np.arctan2(P[0] * Q[1] - P[1] * Q[0], P @ Q))
    if cylinder and side_in * delta < 0.0:   # held to one sense of rotation about u
        delta += side_in * 2.0 * np.pi
    theta = abs(delta) - gp - gq
    if theta <= 0.0:
        return straight
    side = 1.0 if delta >= 0.0 else -1.0
    phip = float(np.arctan2(P[1], P[0]))
    tp, tq = phip + side * gp, phip + delta - side * gq
    H = lp + r * theta + lq
    length = float(np.hypot(H, dz))
    Tp2, Tq2 = r * np.array([np.cos(tp), np.sin(tp)]), r * np.array([np.cos(tq), np.sin(tq)])
    # the straight ends run along the circle's tangents at the tangent points:
    # exact for any lp (as (T − P)/lp, an end within ~1e-15 of the surface gave
    # a direction of length 1.02 — a difference of two nearly equal vectors
    # over lp ~ 1e-7 — and the rim crossing's slope jumped by 2e-4)
    hp = side * np.array([-np.sin(tp), np.cos(tp)])
    hq = -side * np.array([-np.sin(tq), np.cos(tq)])
    hp3, hq3 = hp[0] * e1 + hp[1] * e2, hq[0] * e1 + hq[1] * e2
    dir_p = (H * hp3 + dz * u) / length
    dir_q = (H * hq3 - dz * u) / length
    tangent_p = origin + Tp2[0] * e1 + Tp2[1] * e2 + (zp + dz * lp / H) * u
    tangent_q = origin + Tq2[0] * e1 + Tq2[1] * e2 + (zp + dz * (lp + r * theta) / H) * u
    return length, dir_p, dir_q, tangent_p, tangent_q, True


# The point where a path crosses from a capsule's cylinder onto its end sphere:
# searched over the rim within (chord / r + CROSSING_MARGIN) rad of the chord's
# middle, by CROSSING_SCAN evaluations, then
# CROSSING_STEPS golden-section steps: the scan's bracket (≤ π/4 rad) shrinks
# to ≤ 6e-5 rad, well inside the secant's window (CROSSING_POLISH), which then
# finds the crossing to ~1e-13 rad (40 steps, as first written, shrank it to
# ~1e-10 rad, below what comparing lengths can resolve: 20 of the 69 length
# evaluations of a crossing bought nothing once the secant came).
# Golden section alone on a ±0.25 rad margin missed the shortest crossing by up
# to 2e-5 mm in 600 random cases (tests/test_physics.py).
CROSSING_MARGIN = 0.25
CROSSING_SCAN = 17
CROSSING_STEPS = 20
# then CROSSING_SECANT secant steps on the length's derivative in the crossing
# angle, −(dir_q₁ + dir_p₂)·dc/dφ: the golden section compares lengths, which are
# flat at the minimum (equal to 1e-14 within ~1e-7 rad), so its crossing left
# the path's end directions ~1e-6 off and a flexed finger's extensor path never
# converged (|∇L| stuck at 1e-5 to 1e-4, ~1 N of a 100 N tension); the slope is
# exact, and the secant reaches ~1e-13 rad in 3–5 steps (8 allowed: once the
# ends' directions were exact too, see `_wrap_around`)
CROSSING_SECANT = 8
CROSSING_SECANT_BASE = 1e-6   # rad: the secant's first two points either side
CROSSING_DONE = 1e-14         # rad: a secant step this small ends the search
# rad: the secant polishes the golden section's point and stays this close to it
# (where the slope is nearly flat, a step from a minimum once jumped 1.25 rad)
CROSSING_POLISH = 1e-3


def _crossing_slope(pc, ps, a, u, end, r, e1, e2, phi, side):
    """d/dφ of the length pc → rim point c(φ) (cylinder, held to ``side``) → ps
    (sphere): −(dir_q of the first + dir_p of the second) · dc/dφ."""
    c = end + r * (np.cos(phi) * e1 + np.sin(phi) * e2)
    first = _wrap_around(pc, c, a, u, r, True, side)
    second = _wrap_around(c, ps, end, None, r, False)
    return float(-(first[2] + second[1]) @ (r * (-np.sin(phi) * e1 + np.cos(phi) * e2)))


def _secant_crossing(slope, phi):
    """The crossing angle where ``slope`` vanishes, by `CROSSING_SECANT` secant
    steps from ``phi`` ± `CROSSING_SECANT_BASE`; ``phi`` itself where a step
    leaves ``phi`` ± `CROSSING_POLISH`."""
    lo, hi = phi - CROSSING_POLISH, phi + CROSSING_POLISH
    x0, x1 = phi - CROSSING_SECANT_BASE, phi + CROSSING_SECANT_BASE
    f0, f1 = slope(x0), slope(x1)
    for _ in range(CROSSING_SECANT):
        if f1 == f0:
            break
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        if not lo <= x1 <= hi:
            return phi
        if abs(x1 - x0) <= CROSSING_DONE:
            break
        f1 = slope(x1)
    return x1


def _capsule_wrap(p, q, a, b, r, side=0):
    """The pieces of the shortest path p → q around capsule a–b: a list of
    (start, end, origin, u, cylinder) primitives it runs on in turn (empty: the
    chord), and the lever parameter of its push.  See `wrapped_segment`."""
    s, t = segment_axis_parameters(p, q, a, b)
    ax = b - a
    axl = float(np.linalg.norm(ax))
    u = ax / axl
    if side == 0 and np.linalg.norm(p + s * (q - p) - (a + t * ax)) >= r:
        return [], t
    cyl = _wrap_around(p, q, a, u, r, True, side)
    z = [(cyl[3] - a) @ u, (cyl[4] - a) @ u] if cyl[5] else [(p - a) @ u, (q - a) @ u]
    if cyl[5] and 0.0 <= min(z) and max(z) <= axl:          # on the cylinder
        return [(p, q, a, u, True)], float(np.clip(0.5 * (z[0] + z[1]) / axl, 0.0, 1.0))
    end, out, lever = (b, u, 1.0) if max(z) - axl >= -min(z) else (a, -u, 0.0)
    sph = _wrap_around(p, q, end, None, r, False)
    if sph[5] and (sph[3] - end) @ out >= 0.0 and (sph[4] - end) @ out >= 0.0:
        return [(p, q, end, None, False)], lever             # on the end sphere
    if not cyl[5] and not sph[5]:
        return [], t
    # across the rim: from the cylinder (the end nearer the bone) onto the sphere
    # at the crossing point c on the rim circle that makes the path shortest
    swap = (p - end) @ out > (q - end) @ out
    pc, ps = (q, p) if swap else (p, q)
    e1 = np.cross(u, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(u, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)

    def rim(phi):
        return end + r * (np.cos(phi) * e1 + np.sin(phi) * e2)

    # the held sense of rotation is the path's, p → q: from q (swapped) the
    # cylinder is run backwards, the other sense (held as it was, the crossing
    # search sent a reversed piece the long way round: 58.8 mm for 30.6 mm on a
    # flexed finger's lateral band, so its bridge point never moved)
    side_c = -side if swap else side

    def through(phi):
        c = rim(phi)
        return (_wrap_around(pc, c, a, u, r, True, side_c)[0]
                + _wrap_around(c, ps, end, None, r, False)[0])

    # the crossing lies within a chord's length of the segment: bracket the rim
    # round the angle of the chord's middle (at the two ends' angles, as first
    # written, a segment near the tip could be sent the long way round: 7.7 mm
    # for a 2.4 mm segment of the finger's lateral band)
    mid = 0.5 * (pc + ps) - end
    half = min(np.pi, float(np.linalg.norm(ps - pc)) / r + CROSSING_MARGIN)
    centre = float(np.arctan2(mid @ e2, mid @ e1))
    lo, hi = centre - half, centre + half
    # a coarse scan first (the length is not unimodal over so wide a bracket),
    # then golden section between the best scan point's neighbours
    step = (hi - lo) / (CROSSING_SCAN - 1)
    k = int(np.argmin([through(lo + j * step) for j in range(CROSSING_SCAN)]))
    lo, hi = lo + max(k - 1, 0) * step, lo + min(k + 1, CROSSING_SCAN - 1) * step
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = through(x1), through(x2)
    for _ in range(CROSSING_STEPS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = through(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = through(x2)
    phi = _secant_crossing(lambda f: _crossing_slope(pc, ps, a, u, end, r, e1, e2, f, side_c),
                           0.5 * (lo + hi))
    c = rim(phi)
    pieces = [(pc, c, a, u, True), (c, ps, end, None, False)]
    if swap:
        pieces = [(ps, c, end, None, False), (c, pc, a, u, True)]
    return pieces, lever


def wrapped_segment(p, q, a, b, radius, side=0):
    """The shortest path of a string segment p → q around a capsule (axis a–b,
    ``radius``) that its chord cuts; the chord itself when it does not.

    The frictionless string model (issue 10): where the chord of a segment
    enters a capsule, the segment lies on the capsule's surface instead — on the
    cylinder, the unrolled straight line (tangent, helix, tangent: length
    √(H² + Δz²) with H = √(ρp² − r²) + r θ + √(ρq² − r²) the unrolled horizontal
    length around the axis and Δz the axial rise); on an end sphere, the great
    circle in the plane of its centre, p and q; the shorter way round.  A path
    whose contact would run past the rim where the cylinder meets an end sphere
    crosses the rim: cylinder to the crossing point c, sphere from c, with c on
    the rim circle where the whole is shortest (golden section; at c the two
    pieces meet at an angle of ~1e-10 rad — the geodesic of the C¹ surface).  So
    the length is continuous and exact for any length of segment, and the
    discretisation does not change a wrapped string's length.  (Choosing the
    cylinder or the sphere by the chord alone, as first written, gave a point
    on the sphere a direction tangent to the cylinder: the finger's particles
    over a joint never balanced.)

    The crossing point: a coarse scan over the rim, golden section, then secant
    steps on the exact slope of the length (the golden section alone left the
    directions ~1e-6 off: the length is flat at its minimum); the twins agree to
    1.3e-8 in direction over 400 random segments.

    Known limits: where the length over the rim has two near-equal minima the
    scan takes the lower, so the path may switch between them.  A segment
    reaching past both ends of a bone is wrapped round one end only.

    Returns ``(length, dir_p, dir_q, lever_t, tangent_p, tangent_q, wraps)``:
    length (mm); the unit directions in which the path leaves p and q (a
    tension T pulls p by T·dir_p and q by T·dir_q, and presses the bone with
    −T (dir_p + dir_q), applied at axis parameter ``lever_t``: the middle of the
    contact on the cylinder, the end for a sphere); the tangent points where the
    path meets the surface; and whether it wraps.  One segment (3-vectors); an
    end inside the capsule counts as on its surface.
    """
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    r = float(radius)
    pieces, lever = _capsule_wrap(p, q, a, b, r, side)
    if not pieces:
        d = q - p
        chord = float(np.linalg.norm(d))
        return chord, d / chord, -d / chord, lever, p, q, False
    first = _wrap_around(*pieces[0][:4], r, pieces[0][4], side)
    last = (_wrap_around(*pieces[-1][:4], r, pieces[-1][4], side) if len(pieces) > 1
            else first)
    length = first[0] + (last[0] if len(pieces) > 1 else 0.0)
    return length, first[1], last[2], lever, first[3], last[4], True


def _point_around(p, q, origin, u, r, cylinder, s, side=0):
    """The point at length s along `_wrap_around`'s path from p to q."""
    length, dir_p, dir_q, tangent_p, tangent_q, wraps = _wrap_around(p, q, origin, u, r,
                                                                      cylinder, side)
    straight_p = float(np.linalg.norm(tangent_p - p))
    straight_q = float(np.linalg.norm(tangent_q - q))
    if not wraps or s <= straight_p:
        return p + s * dir_p
    if s >= length - straight_q:
        return q + (length - s) * dir_q
    if cylinder:
        rho = tangent_p - origin - ((tangent_p - origin) @ u) * u
    else:
        rho = tangent_p - origin
        u = np.cross(rho, dir_p)
        u = u / np.linalg.norm(u)
    rad = float(np.linalg.norm(rho))
    w = np.cross(u, rho) / rad
    arc = s - straight_p
    psi = (dir_p @ w) * arc / rad
    return tangent_p - rho + (dir_p @ u) * arc * u + np.cos(psi) * rho + np.sin(psi) * rad * w


def wrapped_segment_point(p, q, a, b, radius, frac, side=0):
    """The point a fraction ``frac`` ∈ [0, 1] of the way along `wrapped_segment`'s
    path from p to q (by length): on its straight ends, or on the arc between
    its tangent points — a helix about the axis on the cylinder (rising by the
    path's constant slope), a great circle on an end sphere.  The frictionless
    string's re-spacing puts particles there (issue 10): a point of the path
    splits it into two paths whose lengths add up to the whole."""
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    r = float(radius)
    pieces, _ = _capsule_wrap(p, q, a, b, r, side)
    if not pieces:
        return p + float(frac) * (q - p)
    lengths = [_wrap_around(*pc[:4], r, pc[4], side)[0] for pc in pieces]
    s = float(frac) * sum(lengths)
    if len(pieces) > 1 and s > lengths[0]:
        return _point_around(*pieces[1][:4], r, pieces[1][4], s - lengths[0], side)
    return _point_around(*pieces[0][:4], r, pieces[0][4], s, side)


# --- exact strings (issue 19): a string's shortest path over several bones -------------
MAX_BRIDGES = 3         # bridge points per string (kernels/paths.py)
PATH_TOL = 1e-9         # |∇L| below which a path is shortest (dimensionless)
CUT_EPS = 1e-9          # a straight piece deeper than CUT_EPS · r in a bone cuts it
FD_STEP = 1e-5          # mm, central differences of the length's gradient
TOUCH_MARGIN = 0.05     # a bridge point inserted at a cut starts this × r off the bone


def string_piece(p, q, capsules, skip=(), stick=(-1, 0)):
    """The shortest path p → q round at most one capsule: the chord, or the
    `wrapped_segment` round the capsule its chord bends most around.  Returns
    ``(length, dir_p, dir_q, capsule, lever_t, tangent_p, tangent_q)``
    (capsule -1: the chord).  ``capsules``: a list of (a, b, radius); capsules
    whose index is in ``skip`` are no obstacle."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    length = float(np.linalg.norm(d))
    best = (length, d / max(length, 1e-300), -d / max(length, 1e-300), -1, 0.0, p, q)
    for c, (a, b, r) in enumerate(capsules):
        if c in skip or r <= 0 or length <= 1e-9:
            continue
        lw, dp, dq, lev, tp, tq, wraps = wrapped_segment(p, q, a, b, r,
                                                         stick[1] if c == stick[0] else 0)
        if wraps and lw > best[0]:
            best = (lw, dp, dq, c, lev, tp, tq)
    return best


def piece_side(p, pc, capsules) -> int:
    """The sense of rotation (±1) of piece ``pc`` from p about its capsule's axis
    (0 for the chord): what a warm-started path holds it to."""
    if pc[3] < 0:
        return 0
    a, b, r = capsules[pc[3]]
    axis = (np.asarray(b) - np.asarray(a)) / np.linalg.norm(np.asarray(b) - np.asarray(a))
    return 1 if np.cross(np.asarray(p) - a, pc[1]) @ axis > 0 else -1


def deepest_cut(p, q, capsules, skip=()):
    """(capsule, s): the capsule (index not in ``skip``) that the straight segment
    p → q enters deepest, -1 for none, and the segment parameter s there."""
    worst, s_worst, gap_worst = -1, 0.0, 0.0
    for c, (a, b, r) in enumerate(capsules):
        if c in skip or r <= 0:
            continue
        s, t = segment_axis_parameters(np.asarray(p, float), np.asarray(q, float),
                                       np.asarray(a, float), np.asarray(b, float))
        gap = float(np.linalg.norm(p + s * (q - p) - (a + t * (b - a)))) - r
        # (a cut at an end is the end lying on the bone: a node in contact)
        if gap < -CUT_EPS * r and gap < gap_worst and 1e-6 < s < 1.0 - 1e-6:
            worst, s_worst, gap_worst = c, s, gap
    return worst, s_worst


def _push_out(p, capsules, margin=0.0):
    for _ in range(2):
        for a, b, r in capsules:
            s, n, dist = capsule_surface_point(p, a, b, r)
            if r > 0 and 1e-12 * r < dist < r:
                p = p + (r * (1.0 + margin) - dist) * n
    return p


def _piece_cut(pc, p, q, capsules, skip_p, skip_q):
    """(capsule, u, v, s): where piece ``pc`` from p to q cuts another capsule:
    its chord, or one of its straight ends (u → v the straight part)."""
    length, dp, dq, c, lev, tp, tq = pc
    parts = [(p, q, skip_p | skip_q)] if c < 0 else [(p, tp, skip_p), (tq, q, skip_q)]
    for u, v, skip in parts:
        cut, s = deepest_cut(u, v, capsules, skip | ({c} if c >= 0 else set()))
        if cut >= 0:
            return cut, u, v, s
    return -1, p, q, 0.0


def _positive_definite(h) -> bool:
    """Sylvester's criterion for a symmetric 3×3."""
    return bool(h[0, 0] > 0 and h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0] > 0
                and np.linalg.det(h) > 0)


def string_path(a, b, capsules, bridges=(), skip_a=(), skip_b=(), max_iter: int = 100):
    """The locally shortest path of a string from a to b outside ``capsules``
    ((a, b, radius) each), the NumPy twin of `ti_tendon.kernels.paths`: a chain
    a → P_1 → … → P_n → b of bridge points, each piece round at most one
    capsule (`string_piece`); bridge points removed where two pieces merge into
    one valid piece (lift-off), inserted where a piece's straight part cuts a
    capsule (touch-down), moved by Newton across their bridge and re-centred on
    it.  ``bridges``: a warm start; ``skip_a``/``skip_b``: capsules that are no
    obstacle to the pieces at a / b (a string tied to a bone's node).

    Returns ``(length, pieces, bridges, gradient)``: mm; the pieces
    (`string_piece` tuples, in order); the bridge points (n, 3); the largest
    |∂L/∂P| over them (dimensionless; ~1e-8 at best where a piece crosses a
    capsule's rim, see `wrapped_segment`)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pts = [np.asarray(p, float) for p in bridges]
    skip_a, skip_b = set(skip_a), set(skip_b)

    def chain():
        nodes = [a] + pts + [b]
        skips = [skip_a] + [set()] * len(pts) + [skip_b]
        return nodes, skips

    def evaluate():
        nodes, skips = chain()
        return [string_piece(nodes[j], nodes[j + 1], capsules, skips[j] | skips[j + 1])
                for j in range(len(nodes) - 1)]

    gmax = 0.0
    for _ in range(max_iter):
        nodes, skips = chain()
        pcs = evaluate()
        changed = False
        for j in range(1, len(pts) + 1):      # lift-off
            skip = skips[j - 1] | skips[j + 1]
            m = string_piece(nodes[j - 1], nodes[j + 1], capsules, skip)
            cut = _piece_cut(m, nodes[j - 1], nodes[j + 1], capsules, skips[j - 1],
                             skips[j + 1])[0]
            c0, c1 = pcs[j - 1][3], pcs[j][3]   # lift-off: a wrap shrunk to nothing
            lifts = c0 < 0 or c1 < 0 or c0 == c1
            if lifts and cut < 0 and m[0] <= (pcs[j - 1][0] + pcs[j][0]) * (1.0 + 1e-12):
                del pts[j - 1]
                changed = True
                break
        if not changed and len(pts) < MAX_BRIDGES:   # touch-down
            for j, pc in enumerate(pcs):
                cut, u, v, s = _piece_cut(pc, nodes[j], nodes[j + 1], capsules, skips[j],
                                          skips[j + 1])
                if cut >= 0:
                    pts.insert(j, _push_out(u + s * (v - u), capsules, TOUCH_MARGIN))
                    changed = True
                    break
        if changed:
            gmax = 1.0
            continue
        gmax = 0.0
        moved = False
        for j in range(1, len(pts) + 1):
            P = pts[j - 1]
            d1, d2 = pcs[j - 1][2], pcs[j][1]
            g = -(d1 + d2)
            gmax = max(gmax, float(np.linalg.norm(g)))
            t1, t2 = pcs[j - 1][6], pcs[j][5]
            step = np.zeros(3)
            if np.linalg.norm(g) > PATH_TOL:
                def grad(Q):
                    return -(string_piece(Q, nodes[j - 1], capsules)[1]
                             + string_piece(Q, nodes[j + 1], capsules)[1])
                H = np.stack([(grad(P + FD_STEP * e) - grad(P - FD_STEP * e)) / (2 * FD_STEP)
                              for e in np.eye(3)], axis=1)
                H = 0.5 * (H + H.T)
                along = d2 if np.linalg.norm(t2 - t1) <= 1e-9 else (t2 - t1) / np.linalg.norm(t2 - t1)
                trace = float(np.sum(np.abs(np.diag(H))))
                H = H + trace * np.outer(along, along) + 1e-9 * trace * np.eye(3)
                if not _positive_definite(H):   # rough where a piece crosses a rim
                    s1 = max(float(np.linalg.norm(P - t1)), 1e-6)
                    s2 = max(float(np.linalg.norm(P - t2)), 1e-6)
                    H = ((np.eye(3) - np.outer(d1, d1)) / s1 + (np.eye(3) - np.outer(d2, d2)) / s2
                         + np.outer(along, along) / min(s1, s2))
                step = -np.linalg.solve(H, g)
                cap = 0.5 * min(pcs[j - 1][0], pcs[j][0])
                if np.linalg.norm(step) > cap:
                    step *= cap / np.linalg.norm(step)
            # a line search: steps 1, 1/2, 1/4, 1/8, then the bridge's middle alone
            now = pcs[j - 1][0] + pcs[j][0]
            along = d2 if np.linalg.norm(t2 - t1) <= 1e-9 else (t2 - t1) / np.linalg.norm(t2 - t1)
            base = P + ((0.5 * (t1 + t2) - P) @ along) * along   # to the bridge's middle, along it
            for alpha in (1.0, 0.5, 0.25, 0.125, 0.0):
                trial = _push_out(base + alpha * step, capsules)
                if (string_piece(trial, nodes[j - 1], capsules)[0]
                        + string_piece(trial, nodes[j + 1], capsules)[0]) < now * (1 - 1e-15):
                    pts[j - 1] = trial
                    moved = True
                    break
        if gmax <= PATH_TOL or not moved:   # (as short as the length can tell)
            break
    pcs = evaluate()
    return sum(pc[0] for pc in pcs), pcs, np.array(pts).reshape(-1, 3), gmax


def path_points(a, b, capsules, bridges=(), skip_a=(), skip_b=(),
                spacing: float = 1.0, sticks=None) -> np.ndarray:
    """(P, 3) points along the string path a → bridges → b (`string_path`), mm:
    each piece from its start, its arc sampled about every ``spacing`` mm
    (straight pieces and arcs: what a result reports as ``path``), and b."""
    nodes = [np.asarray(a, float)] + [np.asarray(p, float) for p in bridges] + [np.asarray(b, float)]
    skips = [set(skip_a)] + [set()] * len(bridges) + [set(skip_b)]
    pts = []
    for j in range(len(nodes) - 1):
        p, q = nodes[j], nodes[j + 1]
        stick = tuple(sticks[j]) if sticks is not None else (-1, 0)
        pc = string_piece(p, q, capsules, skips[j] | skips[j + 1], stick)
        if pc[3] < 0:
            pts.append(p)
            continue
        ca, cb, r = capsules[pc[3]]
        side = stick[1] if pc[3] == stick[0] else 0
        n = max(2, int(np.ceil(pc[0] / spacing)))
        pts += [wrapped_segment_point(p, q, ca, cb, r, f, side) for f in np.arange(n) / n]
    pts.append(nodes[-1])
    return np.array(pts)

"""A string segment wrapped round one capsule, written once (NumPy):
`wrapped_segment` (tangent, helix or great circle, tangent, across the rim
where needed) and `wrapped_segment_point`.  Units: mm.

The ``ti.func`` twin is `ti_tendon.kernels.physics.wrapped_segment_side`,
tested against this module (tests/test_physics.py); a string's shortest path
over several capsules is `ti_tendon.paths`; the element law, the capsule's
closest point and the lever rule are `ti_tendon.physics`.  (Split out of the
physics module by issue 22: one room per job.)
"""
from __future__ import annotations

import numpy as np

from .physics import CAPSULE, CYLINDER, SPHERE, cross3, norm3


# --- a string segment wrapped around a capsule (issue 10) -----------------------------
HOLD_ANGLE = 0.5 * np.pi   # rad: a wrap's held sense of rotation counts past this (`_wrap_around`)
# a chord nearest the axis at one of its ends, that end within END_TOUCH · r of
# the surface, touches the capsule there and leaves it: it does not wrap.  (Taken
# as a cut, a node lying on an end sphere — the finger's C1 on the metacarpal's
# head, to the contact tolerance — had its string sent round the cylinder and
# back across the rim: 44.2 mm for a 26.3 mm chord, on a sampled finger.)
END_TOUCH = 1e-9


def segment_axis_parameters(p, q, a, b):
    """(s, t): parameters of the closest points of segments p–q and a–b (each in
    [0, 1]; parallel segments: s = 0).  One pair of segments (3-vectors)."""
    d1, d2, r = q - p, b - a, p - a
    aa, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if e <= 0.0:   # a point axis (a sphere): the segment's point nearest a
        return (float(np.clip(-(d1 @ r) / aa, 0.0, 1.0)) if aa > 1e-30 else 0.0), 0.0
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
    chord = norm3(d)
    straight = (chord, d / max(chord, 1e-300), -d / max(chord, 1e-300), p, q, False)
    if cylinder:
        zp, zq = (p - origin) @ u, (q - origin) @ u
        pp, qp = p - origin - zp * u, q - origin - zq * u
        dz = zq - zp
    else:
        pp, qp = p - origin, q - origin
        u = cross3(pp, qp)
        if norm3(u) <= 1e-12 * norm3(pp) * norm3(qp):
            u = cross3(pp, [1.0, 0.0, 0.0])
            if norm3(u) < 1e-6 * norm3(pp):
                u = cross3(pp, [0.0, 1.0, 0.0])
        u = u / norm3(u)
        zp, dz = 0.0, 0.0
    e1 = pp / max(norm3(pp), 1e-300)
    e2 = cross3(u, e1)
    P = np.array([pp @ e1, pp @ e2])
    Q = np.array([qp @ e1, qp @ e2])
    rp, rq = max(norm3(P), r), max(norm3(Q), r)
    lp, lq = np.sqrt(rp * rp - r * r), np.sqrt(rq * rq - r * r)
    # the tangent half-angles, atan2(l, r): acos(r/ρ) loses half the digits for
    # an end near the surface (its slope is 1/γ), ~1e-8 mm of noise in the length
    gp, gq = np.arctan2(lp, r), np.arctan2(lq, r)
    # round the axis the short way, from P's angle by Δ to Q's; the chord cuts
    # the circle when |Δ| exceeds the two tangent half-angles (else straight)
    delta = float(np.arctan2(P[0] * Q[1] - P[1] * Q[0], P @ Q))
    # held to one sense of rotation about u: the short way's rotation flips sign
    # at half a turn, where a held wrap goes on the long way; near zero the sense
    # changes continuously (a path swinging into a plane through the axis, over
    # an end cap), so it is held only past HOLD_ANGLE.  Held always, a finger's
    # proximal slip lying in the midline (Δ = ±1e-17 by rounding) was sent a
    # full turn round the phalanx now and then: 64 mm for 22.7, 1,714 N for 100
    # (issue 19's distal/flexed/interosseous chatter).
    if cylinder and side_in * delta < 0.0 and abs(delta) > HOLD_ANGLE:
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
# A warm crossing (issue 19's speed): a piece evaluated again one sweep later
# crosses the rim near where it did, so the secant starts from the last
# crossing angle (within ±CROSSING_WARM rad of it, and inside the full search's
# bracket) and the scan and golden section run only where it does not converge
# to a minimum there.  A cold crossing costs 40–55 length evaluations, a warm
# one ~6: over the finger, a crossing was ~40 times a single wrap's cost (10.7
# against 0.25 µs a call, 2 threads) and most of an exact-strings sweep.
CROSSING_WARM = 0.05
RIM_NONE, RIM_AT_A, RIM_AT_B = 0, 1, 2   # where a piece crossed a rim: no rim, a's, b's
# a solved piece's tangent point this far (× r) past a rim still counts as on the
# cylinder (`solved_wrap_points`; the two surfaces meet there with one tangent plane)
SOLVED_RIM_SLACK = 1e-9


def _crossing_slope(pc, ps, a, u, end, r, e1, e2, phi, side):
    """d/dφ of the length pc → rim point c(φ) (cylinder, held to ``side``) → ps
    (sphere): −(dir_q of the first + dir_p of the second) · dc/dφ."""
    c = end + r * (np.cos(phi) * e1 + np.sin(phi) * e2)
    first = _wrap_around(pc, c, a, u, r, True, side)
    second = _wrap_around(c, ps, end, None, r, False)
    return float(-(first[2] + second[1]) @ (r * (-np.sin(phi) * e1 + np.cos(phi) * e2)))


def _secant_crossing(slope, phi, window=CROSSING_POLISH):
    """(angle, converged): the crossing angle where ``slope`` vanishes, by
    `CROSSING_SECANT` secant steps from ``phi`` ± `CROSSING_SECANT_BASE`;
    ``phi`` itself (not converged) where a step leaves ``phi`` ± ``window``.
    Converged: a step ≤ `CROSSING_DONE` (or a flat slope) where the slope
    rises (a minimum of the length)."""
    lo, hi = phi - window, phi + window
    x0, x1 = phi - CROSSING_SECANT_BASE, phi + CROSSING_SECANT_BASE
    f0, f1 = slope(x0), slope(x1)
    for _ in range(CROSSING_SECANT):
        if f1 == f0:
            return x1, True
        rising = (f1 - f0) / (x1 - x0) > 0.0
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        if not lo <= x1 <= hi:
            return phi, False
        if abs(x1 - x0) <= CROSSING_DONE:
            return x1, rising
        f1 = slope(x1)
    return x1, False


def _capsule_wrap(p, q, a, b, r, side=0, guess=(0.0, RIM_NONE)):
    """The pieces of the shortest path p → q around capsule a–b: a list of
    (start, end, origin, u, cylinder) primitives it runs on in turn (empty: the
    chord), the lever parameter of its push, and where it crosses a rim,
    ``(angle, RIM_AT_A or RIM_AT_B)`` (``(0, RIM_NONE)`` where it does not).
    ``guess``: such a crossing of the piece found before, where the search for
    this one starts (`CROSSING_WARM`).  See `wrapped_segment`."""
    s, t = segment_axis_parameters(p, q, a, b)
    ax = b - a
    axl = norm3(ax)
    u = ax / axl if axl > 0.0 else np.zeros(3)   # (a zero axis: a sphere, `bone_axis`)
    none = (0.0, RIM_NONE)
    gap = norm3(p + s * (q - p) - (a + t * ax))
    if side == 0 and (gap >= r or (gap >= r * (1.0 - END_TOUCH) and (s <= 0.0 or s >= 1.0))):
        return [], t, none
    cyl = _wrap_around(p, q, a, u, r, True, side)
    if axl <= 0.0:   # no cylinder: the sphere alone (its "end" at a, held by nothing)
        cyl = cyl[:5] + (False,)
    z = [(cyl[3] - a) @ u, (cyl[4] - a) @ u] if cyl[5] else [(p - a) @ u, (q - a) @ u]
    if cyl[5] and 0.0 <= min(z) and max(z) <= axl:          # on the cylinder
        return [(p, q, a, u, True)], float(np.clip(0.5 * (z[0] + z[1]) / axl, 0.0, 1.0)), none
    at_b = max(z) - axl >= -min(z)
    end, out, lever = (b, u, 1.0) if at_b else (a, -u, 0.0)
    sph = _wrap_around(p, q, end, None, r, False)
    if sph[5] and (sph[3] - end) @ out >= 0.0 and (sph[4] - end) @ out >= 0.0:
        return [(p, q, end, None, False)], lever, none       # on the end sphere
    if not cyl[5] and not sph[5]:
        return [], t, none
    rim_code = RIM_AT_B if at_b else RIM_AT_A
    # across the rim: from the cylinder (the end nearer the bone) onto the sphere
    # at the crossing point c on the rim circle that makes the path shortest
    swap, pc, ps, e1, e2 = _across(p, q, end, out, u)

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
    half = min(np.pi, norm3(ps - pc) / r + CROSSING_MARGIN)
    centre = float(np.arctan2(mid @ e2, mid @ e1))
    lo, hi = centre - half, centre + half
    slope = lambda f: _crossing_slope(pc, ps, a, u, end, r, e1, e2, f, side_c)  # noqa: E731
    phi, warm = None, guess[1] == rim_code
    if warm:
        phi, warm = _secant_crossing(slope, float(guess[0]), CROSSING_WARM)
    if warm and lo <= phi <= hi:
        return _rim_pieces(pc, ps, rim(phi), a, u, end, swap), lever, (phi, rim_code)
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
    phi = _secant_crossing(slope, 0.5 * (lo + hi))[0]
    return _rim_pieces(pc, ps, rim(phi), a, u, end, swap), lever, (phi, rim_code)


def rim_frame(u):
    """(e1, e2): the frame of circles about the unit axis u (a rim, a crease;
    angle φ from e1 towards e2)."""
    e1 = cross3(u, [1.0, 0.0, 0.0])
    if norm3(e1) < 0.5:
        e1 = cross3(u, [0.0, 1.0, 0.0])
    e1 /= norm3(e1)
    return e1, cross3(u, e1)


def _across(p, q, end, out, u):
    """(swap, pc, ps, e1, e2) of a path p → q across the rim at ``end`` (``out``
    the axis away from the bone there): pc the end on the cylinder's side, ps
    the other (swapped where that is q), and the rim's frame (`rim_frame`)."""
    swap = (p - end) @ out > (q - end) @ out
    pc, ps = (q, p) if swap else (p, q)
    return (swap, pc, ps) + rim_frame(u)


def _rim_pieces(pc, ps, c, a, u, end, swap):
    """The two primitives of a path across the rim at c: pc → c on the
    cylinder, c → ps on the sphere (in the path's order: reversed if ``swap``)."""
    if swap:
        return [(ps, c, end, None, False), (c, pc, a, u, True)]
    return [(pc, c, a, u, True), (c, ps, end, None, False)]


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
    pieces, lever, _ = _capsule_wrap(p, q, a, b, r, side)
    if not pieces:
        d = q - p
        chord = norm3(d)
        return chord, d / chord, -d / chord, lever, p, q, False
    first = _wrap_around(*pieces[0][:4], r, pieces[0][4], side)
    last = (_wrap_around(*pieces[-1][:4], r, pieces[-1][4], side) if len(pieces) > 1
            else first)
    length = first[0] + (last[0] if len(pieces) > 1 else 0.0)
    return length, first[1], last[2], lever, first[3], last[4], True


def _points_around(p, q, origin, u, cylinder, s, around):
    """(len(s), 3): the points at lengths ``s`` along the path ``around`` from p
    to q (`_wrap_around`'s returns: the path found once)."""
    length, dir_p, dir_q, tangent_p, tangent_q, wraps = around
    s = np.asarray(s, float)
    out = p + s[:, None] * dir_p
    if not wraps:
        return out
    straight_p = norm3(tangent_p - p)
    straight_q = norm3(tangent_q - q)
    last = s >= length - straight_q
    out[last] = q + (length - s[last])[:, None] * dir_q
    on = (s > straight_p) & ~last
    if not on.any():
        return out
    if cylinder:
        rho = tangent_p - origin - ((tangent_p - origin) @ u) * u
    else:
        rho = tangent_p - origin
        u = cross3(rho, dir_p)
        u = u / norm3(u)
    rad = norm3(rho)
    w = cross3(u, rho) / rad
    arc = s[on] - straight_p
    psi = (dir_p @ w) * arc / rad
    out[on] = (tangent_p - rho + ((dir_p @ u) * arc)[:, None] * u
               + np.cos(psi)[:, None] * rho + (np.sin(psi) * rad)[:, None] * w)
    return out


def wrapped_segment_point(p, q, a, b, radius, frac, side=0):
    """The point a fraction ``frac`` ∈ [0, 1] of the way along `wrapped_segment`'s
    path from p to q (by length): on its straight ends, or on the arc between
    its tangent points — a helix about the axis on the cylinder (rising by the
    path's constant slope), a great circle on an end sphere.  The frictionless
    string's re-spacing puts particles there (issue 10): a point of the path
    splits it into two paths whose lengths add up to the whole."""
    return wrapped_segment_points(p, q, a, b, radius, [frac], side)[0]


def wrapped_segment_points(p, q, a, b, radius, fracs, side=0, guess=(0.0, RIM_NONE)):
    """(F, 3): `wrapped_segment_point` at every fraction of ``fracs``, the path
    found once (its rim crossing is a search of ~60 length evaluations: per
    point, placing the finger's particles took 90 % of an exact-strings solve);
    ``guess``: a rim crossing to start from (`_capsule_wrap`)."""
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    return _points_on(p, q, float(radius), np.asarray(fracs, float),
                      _capsule_wrap(p, q, a, b, float(radius), side, guess)[0], side)


def _points_on(p, q, r, fracs, pieces, side):
    """(F, 3): the points at fractions ``fracs`` (by length) along the path p → q
    made of ``pieces`` (`_capsule_wrap`'s primitives; none: the chord)."""
    if not pieces:
        return p + fracs[:, None] * (q - p)
    around = [_wrap_around(*pc[:4], r, pc[4], side) for pc in pieces]
    lengths = [w[0] for w in around]
    s = fracs * sum(lengths)
    second = (s > lengths[0]) if len(pieces) > 1 else np.zeros(len(s), bool)
    points = np.empty((len(fracs), 3))
    points[~second] = _points_around(*pieces[0][:4], pieces[0][4], s[~second], around[0])
    if second.any():
        points[second] = _points_around(*pieces[1][:4], pieces[1][4], s[second] - lengths[0],
                                        around[1])
    return points


# --- the obstacle kinds' one wrap dispatch (ti_tendon.physics: SHAPES) ---------------
# A cylinder's stand-in capsule reaches CYLINDER_REACH axis lengths (plus the
# radius and the segment's length) past the segment's projection on its axis:
# the wrap's tangent points lie between the ends' projections (the helix rises
# linearly), so its rims are never met — the margin only keeps rounding away.
CYLINDER_REACH = 1.0


def bone_axis(p, q, a, b, r, kind=CAPSULE):
    """(a', b', t0, t1): the capsule a'–b' (radius r) whose wrap of segment
    p → q is the wrap of the obstacle of ``kind`` about a–b, and the parameters
    on a–b of a' and b' (a lever t' on a'–b' is t0 + t' (t1 − t0) on a–b): a
    capsule itself (0, 1); a sphere a–a (b = a already: one node); a cylinder
    the stretch of its infinite axis past the ends' projections
    (`CYLINDER_REACH`)."""
    if kind == CYLINDER:
        ab = b - a
        ll = float(ab @ ab)
        tp, tq = float((p - a) @ ab) / ll, float((q - a) @ ab) / ll
        m = CYLINDER_REACH + (r + norm3(q - p)) / np.sqrt(ll)
        t0, t1 = min(tp, tq) - m, max(tp, tq) + m
        return a + t0 * ab, a + t1 * ab, t0, t1
    if kind == SPHERE:
        return a, a, 0.0, 1.0
    return a, b, 0.0, 1.0


def bone_wrap(p, q, a, b, radius, side=0, kind=CAPSULE):
    """`wrapped_segment` round an obstacle of ``kind`` (`bone_axis`): the same
    returns, the lever parameter on a–b."""
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    a2, b2, t0, t1 = bone_axis(p, q, a, b, float(radius), kind)
    length, dp, dq, lev, tp, tq, wraps = wrapped_segment(p, q, a2, b2, radius, side)
    return length, dp, dq, t0 + lev * (t1 - t0), tp, tq, wraps


def bone_wrap_points(p, q, a, b, radius, fracs, side=0, kind=CAPSULE, guess=(0.0, RIM_NONE)):
    """`wrapped_segment_points` round an obstacle of ``kind`` (`bone_axis`)."""
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    a2, b2, _, _ = bone_axis(p, q, a, b, float(radius), kind)
    return wrapped_segment_points(p, q, a2, b2, radius, fracs, side, guess)


def solved_wrap_points(p, q, a, b, radius, fracs, solved, side=0, kind=CAPSULE):
    """`bone_wrap_points` of a piece whose wrap is already solved at these very
    points (the exact-strings kernel's last evaluation): ``solved`` =
    (length, straight_p, dir_p, straight_q, dir_q, (φ, rim)) — its length, its
    straight ends, the directions it leaves p and q in, and its rim crossing
    (`RIM_NONE`: none).  Its primitives come from those (the tangent points'
    axial coordinates tell the cylinder from an end sphere; a crossing is at
    its angle) instead of `_capsule_wrap`'s search, whose rim crossings were
    most of sampling the sensitivity study's paths (secant steps and scans: ~2
    of its 2.8 s); a wrap on one primitive is that path itself, not solved
    again (`_wrap_around`: 0.3 s more of the study's 1.1 s of sampling)."""
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    r = float(radius)
    a, b, _, _ = bone_axis(p, q, a, b, r, kind)
    length, straight_p, dir_p, straight_q, dir_q, (phi, rim) = solved
    ax = b - a
    axl = norm3(ax)
    u = ax / axl if axl > 0.0 else np.zeros(3)
    fracs = np.asarray(fracs, float)
    if rim == RIM_NONE:
        dir_p, dir_q = np.asarray(dir_p, float), np.asarray(dir_q, float)
        tangent_p, tangent_q = p + straight_p * dir_p, q + straight_q * dir_q
        z = [(tangent_p - a) @ u, (tangent_q - a) @ u]
        slack = SOLVED_RIM_SLACK * r     # (a tangent point on the rim, to rounding)
        on_cylinder = axl > 0.0 and min(z) >= -slack and max(z) <= axl + slack
        origin = a if on_cylinder or 0.5 * (z[0] + z[1]) <= 0.5 * axl else b
        return _points_around(p, q, origin, u if on_cylinder else None, on_cylinder,
                              fracs * float(length),
                              (float(length), dir_p, dir_q, tangent_p, tangent_q, True))
    end, out = (b, u) if rim == RIM_AT_B else (a, -u)
    swap, pc, ps, e1, e2 = _across(p, q, end, out, u)
    pieces = _rim_pieces(pc, ps, end + r * (np.cos(phi) * e1 + np.sin(phi) * e2), a, u,
                         end, swap)
    return _points_on(p, q, r, fracs, pieces, side)


def bone_cut(p, q, a, b, r, kind=CAPSULE):
    """(s, t, gap): the closest points of segment p → q and the obstacle's axis
    (s on the segment, t on a–b) and the distance there minus r (< 0: the
    segment enters the obstacle)."""
    p, q, a, b = (np.asarray(v, float) for v in (p, q, a, b))
    a2, b2, t0, t1 = bone_axis(p, q, a, b, r, kind)
    s, t = segment_axis_parameters(p, q, a2, b2)
    gap = float(np.linalg.norm(p + s * (q - p) - (a2 + t * (b2 - a2)))) - r
    return s, t0 + t * (t1 - t0), gap

"""Exact strings (issue 19): each string's shortest path over the bones, per string.

A string is one element: its path from end node A to end node B is the
locally shortest curve outside every bone, and its tension is one number.
Such a path is straight pieces and arcs on single convex obstacles, joined by
straight *bridges* between obstacles.  We solve it as a chain
A → P_1 → … → P_n → B of *bridge points* (n ≤ `MAX_BRIDGES`, adaptive), each
piece between consecutive points being the exact shortest path round at most
one bone (`piece`: the chord, or `wrapped_segment` round the bone the chord
bends most around).  Per sweep of the relaxation, warm-started from the last
path (the bridge points live in the solver's state):

1. pieces — every piece of the chain evaluated once (`_evaluate`);
2. structure — a bridge point whose two pieces merge into one valid piece
   (cutting no other bone) is removed (lift-off: the merged path is never
   longer; also where one of its wraps has shrunk under `LIFT_ARC`); a
   piece whose straight part cuts another bone gets a new bridge point there,
   pushed out of that bone (touch-down) — or, where that part leaves a bridge
   point into the bone the point's other piece wraps, the point is re-seated
   where the part leaves the bone;
3. bridge points — a Newton step of each point across its bridge (the
   Hessian of the path length by central differences of its exact gradient,
   the bridge's own direction — where the length does not change — stiffened
   away), and the point re-centred halfway along its bridge, so it stays in
   free space where the length is smooth;
4. crease points — where two capsules share a node, a bridge point can be
   held on the concave crease between them (`crease_circle`: the smaller
   one's cylinder meets the larger one's end sphere), where a free point
   cannot rest: a touch-down or re-seat near a crease puts the point on it;
   it is stepped along the circle (1-D Newton, `_crease_step`) and released
   as a free point where the string pulls it off a bone and that is shorter.
   Its index lives in ``stick[…, j, 2]`` (the crease of the point piece j
   starts at); its pressure on both bones is `strings.crease_pressure`;
5. a path that ends stalled far from shortest is tried afresh from its chord
   (`shortest_path`), kept where the fresh one is valid and shorter.

Prototype on the finger's 24 chain-model equilibria (NumPy, this module's
twin `ti_tendon.paths.string_path`): every string needs at most one bridge
point (the lateral bands over the flexed PIP); a wrap round one capsule is
the closed form with none.  The bridge step: Newton with the Hessian by
central differences of the exact gradient (the geometric stiffness of the
straight ends, (I − d dᵀ)/s each, where that is not positive definite),
taken from the point moved to its bridge's middle *along the bridge only*
(re-centred on the midpoint itself the step did not fit: |∇L| fell by ~0.6
per step; now, from a flexed lateral band's kink of 0.41: 0.18, 0.04, 8.5e-3,
1.7e-4, 6.5e-7, 5e-9), then a line search on the length.

Known limits: a piece cutting a second bone when all `MAX_BRIDGES` points
are in use stays as it is.  Only a piece's straight parts are tested for
cuts, not its arc (a prototype that chose the valid wrap first found a path
round the metacarpal's head 0.06 mm shorter than the oracle's, its arc
through the proximal phalanx; the crease points above reach the oracle's
length without an arc test on the sampled fingers, and the arc test's
closed form for a crease pair is in docs/engine.md).  Creases are only
between capsules of different radii.  The path is exact only as far as its pieces are:
the flexed finger's stall at 0.3–16 N (a bridge point that never moved, and
the extensor's path stuck at |∇L| ~ 1e-3 over the MCP) came from the wrap, not
from this module — a reversed piece held to the wrong sense across a rim, and
a rim crossing whose directions were ~1e-6 off (`ti_tendon.physics`); with
those fixed the draped finger's 24 cases converge in 168–2,155 sweeps.
"""
import taichi as ti

from .access import get3
from .physics import (RIM_NONE, axis_unit, bone_axis, bone_parameter, segment_axis_parameters,
                      solve_sym3, vec3, wrapped_segment_side)

# the path's constants are the NumPy twin's (ti_tendon.physics): bridge points per
# string (the finger needs at most 1), |∇L| below which a path is shortest, the
# depth (× r) that cuts a bone, the central-difference step (mm), and where a new
# bridge point starts (× r off the bone: in free space, where the length is
# smooth; on the surface the two-bone test case gathered points that never moved)
from ..paths import (CREASE_CAP, CREASE_ENTER, CREASE_EXIT, CREASE_SETTLED,  # noqa: E402
                     CREASE_STEP, CUT_EPS, FD_STEP, LEAVE_STEPS, LIFT_ARC, MAX_BRIDGES,
                     PATH_TOL, CRAWL, RESTART_GRAD, TOUCH_MARGIN)

PIECE_SLOTS = 1 + 24 * MAX_BRIDGES   # piece requests (`_request`)
LINE_STEPS = 5     # line search of a bridge point: steps 1, 1/2, 1/4, 1/8, 0
# what a bridge point's line search tries (`trial[..., 6]`): free steps, turns
# along its crease, or its release from the crease as a free point.  (``trial``
# per point: base 0:3, step 3:6, kind 6; the search's state 7 — 0 searching,
# 1 + t trial t taken — and 8, its first shorter trial, -1 none: `_line_search`)
TRY_FREE = 0
TRY_TURN = 1
TRY_RELEASE = 2


@ti.func
def _get_bridge(bx: ti.template(), b, k, j):
    return vec3(bx[b, k, j, 0], bx[b, k, j, 1], bx[b, k, j, 2])


@ti.func
def _set_bridge(bx: ti.template(), b, k, j, p):
    for c in ti.static(range(3)):
        bx[b, k, j, c] = p[c]


@ti.func
def crease_circle(x: ti.template(), b, cr, joints: ti.template(), bones: ti.template(),
                  bone_r: ti.template()):
    """(ok, J, O, u, r, R) of crease ``cr`` (a row of ``joints``: two bones and the
    node J they share): for radii R > r, the circle of radius r about
    O = J + h u, h = sqrt(R² − r²), in the plane normal to u (the smaller bone's
    axis away from J), where that bone's cylinder meets the larger one's end
    sphere.  ``ok`` is false for equal radii or a bone shorter than h
    (`ti_tendon.paths.crease_circle`)."""
    ok = False
    J = vec3(0.0)
    O = vec3(0.0)
    u = vec3(0.0, 0.0, 1.0)
    r = 0.0
    R = 0.0
    if cr >= 0:
        c1 = joints[cr, 0]
        c2 = joints[cr, 1]
        jn = joints[cr, 2]
        if c1 >= 0:
            r1 = bone_r[b, c1]
            r2 = bone_r[b, c2]
            small = ti.select(r1 < r2, c1, c2)
            R = ti.max(r1, r2)
            r = ti.min(r1, r2)
            far = ti.select(bones[small, 0] == jn, bones[small, 1], bones[small, 0])
            J = get3(x, b, jn)
            axis = get3(x, b, far) - J
            length = axis.norm()
            if r > 0.0 and R - r > 1e-9 * R and length > 0.0:
                u = axis / length
                h = ti.sqrt(R * R - r * r)
                if h < length:
                    ok = True
                    O = J + h * u
    return ok, J, O, u, r, R


@ti.func
def crease_project(p, O, u, r):
    """The point of the crease circle (centre O, normal u, radius r) nearest p."""
    d = p - O
    d -= d.dot(u) * u
    if d.norm() <= 1e-12 * r:
        d = u.cross(vec3(1.0, 0.0, 0.0))
        if d.norm() < 0.5:
            d = u.cross(vec3(0.0, 1.0, 0.0))
    return O + r * d.normalized()


@ti.func
def crease_turn(X, O, u, r, ds):
    """The point of the crease circle ``ds`` (mm, along the circle) from its point X,
    positive in the sense of u × (X − O)."""
    e1 = (X - O) / r
    e2 = u.cross(e1)
    return O + r * (ti.cos(ds / r) * e1 + ti.sin(ds / r) * e2)


@ti.func
def near_crease(x: ti.template(), b, p, c, joints: ti.template(), bones: ti.template(),
                bone_r: ti.template()):
    """(crease, X): the crease of bone c nearest p within `CREASE_ENTER` × its
    radius (-1: none) and its point X nearest p."""
    best = -1
    nearest = CREASE_ENTER
    X = p
    for cr in range(joints.shape[0]):
        if joints[cr, 0] >= 0 and (joints[cr, 0] == c or joints[cr, 1] == c):
            ok, J, O, u, r, R = crease_circle(x, b, cr, joints, bones, bone_r)
            if ok:
                on = crease_project(p, O, u, r)
                if (p - on).norm() < nearest * r:
                    best = cr
                    nearest = (p - on).norm() / r
                    X = on
    return best, X


@ti.func
def piece(x: ti.template(), b, p, q, node_p, node_q, stick_bone, stick_side, guess,
          guess_rim, bones: ti.template(), bone_r: ti.template()):
    """(length, dir_p, dir_q, bone, lever_t, straight_p, straight_q, side) of the
    shortest path p → q round at most one bone: the chord, or the
    `wrapped_segment` round the bone it bends most around (bone -1: the chord).
    A bone one of whose nodes is ``node_p`` or ``node_q`` (user node indices,
    -1 for a bridge point) is no obstacle to it (a string tied to a bone).
    ``stick_bone``/``stick_side``: the bone this piece wrapped last and its
    sense of rotation about the bone's axis (±1), held while it stays wrapped
    — "the shorter way round" flips when a wrap passes half a turn (a free end
    hanging below its bone went round the other side).  ``side``: the sense
    of the wrap found (0 for the chord).  ``guess``, ``guess_rim``: where the
    piece crossed a rim of its held bone last (`wrapped_segment_side`); the
    returned φ, rim: where it crosses now."""
    d = q - p
    length = d.norm()
    dir_p = d / ti.max(length, 1e-30)
    dir_q = -dir_p
    bone = -1
    lever = 0.0
    sp = length
    sq = length
    side = 0
    phi = 0.0
    rim = RIM_NONE
    for c in range(bones.shape[0]):
        ia = bones[c, 0]
        ib = bones[c, 1]
        if (bone_r[b, c] > 0.0 and length > 1e-9 and node_p != ia and node_p != ib
                and node_q != ia and node_q != ib):
            # the capsule standing for bone c's kind (`bone_axis`), its lever mapped back
            a, e, t0, t1 = bone_axis(bones[c, 2], p, q, get3(x, b, ia), get3(x, b, ib),
                                     bone_r[b, c])
            held = 0.0
            g_rim = RIM_NONE
            if c == stick_bone:
                held = ti.cast(stick_side, float)
                g_rim = guess_rim
            lw, da, db, lev, w, s_a, s_b, f, at = wrapped_segment_side(p, q, a, e, bone_r[b, c],
                                                                       held, guess, g_rim)
            # (the first wrap is taken even where rounding makes it no longer
            # than the chord: a chord along a bone's surface dips into it by
            # ~1e-12 mm, and taken as the chord it "cut" the bone, so a
            # touch-down point went in mid-bone, was lifted off, went in again)
            if w and (lw > length or bone < 0):
                length = lw
                dir_p = da
                dir_q = db
                bone = c
                lever = t0 + lev * (t1 - t0)
                sp = s_a
                sq = s_b
                phi = f
                rim = at
                u = axis_unit(e - a)
                turn = (p - a).cross(da).dot(u)
                side = ti.select(turn > 0.0, 1, -1)
                # (a wrap on one end sphere alone holds no sense: `paths.piece_side`)
                zp = (p + s_a * da - a).dot(u)
                zq = (q + s_b * db - a).dot(u)
                axl = (e - a).norm()
                if (zp <= 0.0 and zq <= 0.0) or (zp >= axl and zq >= axl):
                    side = 0
    return length, dir_p, dir_q, bone, lever, sp, sq, side, phi, rim


@ti.func
def deepest_cut(x: ti.template(), b, p, q, skip, node_p, node_q, bones: ti.template(),
                bone_r: ti.template()):
    """(bone, s): the bone other than ``skip`` that the straight segment p → q
    enters deepest (-1: none) and the segment parameter s ∈ [0, 1] there."""
    worst = -1
    s_worst = 0.0
    gap_worst = 0.0
    for c in range(bones.shape[0]):
        ia = bones[c, 0]
        ib = bones[c, 1]
        if (c != skip and bone_r[b, c] > 0.0 and node_p != ia and node_p != ib and node_q != ia
                and node_q != ib):
            a, e, t0, t1 = bone_axis(bones[c, 2], p, q, get3(x, b, ia), get3(x, b, ib),
                                     bone_r[b, c])
            s, t = segment_axis_parameters(p, q, a, e)
            gap = (p + s * (q - p) - (a + t * (e - a))).norm() - bone_r[b, c]
            # (a cut at an end is the end lying on the bone: a node in contact)
            if gap < -CUT_EPS * bone_r[b, c] and gap < gap_worst and s > 1e-6 and s < 1.0 - 1e-6:
                worst = c
                s_worst = s
                gap_worst = gap
    return worst, s_worst


@ti.func
def push_out(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), margin):
    """p moved radially out of every bone it is inside, to ``margin`` × the
    radius beyond its surface (two passes)."""
    for _ in range(2):
        for c in range(bones.shape[0]):
            a = get3(x, b, bones[c, 0])
            e = get3(x, b, bones[c, 1])
            ab = e - a
            t = bone_parameter(p, a, e, bones[c, 2])
            d = p - (a + t * ab)
            dist = d.norm()
            if dist < bone_r[b, c] and dist > 1e-12 * bone_r[b, c]:   # (no bones: r = 0)
                p += (bone_r[b, c] * (1.0 + margin) - dist) / dist * d
    return p


@ti.func
def chain_point(x: ti.template(), b, k, j, n, na, nb, bx: ti.template()):
    """Point j of string k's chain A, P_1 … P_n, B and its user node (-1: a bridge point)."""
    p = get3(x, b, na)
    node = na
    if j == n + 1:
        p = get3(x, b, nb)
        node = nb
    elif j > 0:
        p = _get_bridge(bx, b, k, j - 1)
        node = -1
    return p, node


@ti.func
def _dir(pc_dir: ti.template(), b, k, j, end):
    return vec3(pc_dir[b, k, j, 3 * end], pc_dir[b, k, j, 3 * end + 1],
                pc_dir[b, k, j, 3 * end + 2])


@ti.func
def _trial_point(x: ti.template(), b, k, j, t, trial: ti.template(), stick: ti.template(),
                 joints: ti.template(), bones: ti.template(), bone_r: ti.template()):
    """Line-search trial t of bridge point j: base + α step (α = 1, 1/2, 1/4,
    1/8, then 0: the base alone), outside every bone — for a point on a crease
    (`TRY_TURN`) the base turned along the circle by α × the step's length, and
    its release (`TRY_RELEASE`) with α = 1, 0.1, 0.01, 0.001, then 0 (the
    transverse band's point left its crease 1e-5 r off: 0.01 r, 1e-3 r, 1e-4 r
    made it longer)."""
    alpha = 0.0
    if t < LINE_STEPS - 1:
        alpha = 0.5 ** t
    base = vec3(trial[b, k, j - 1, 0], trial[b, k, j - 1, 1], trial[b, k, j - 1, 2])
    step = vec3(trial[b, k, j - 1, 3], trial[b, k, j - 1, 4], trial[b, k, j - 1, 5])
    kind = ti.cast(trial[b, k, j - 1, 6], ti.i32)
    if kind == TRY_RELEASE and t < LINE_STEPS - 1:
        alpha = 0.1 ** t
    point = base + alpha * step
    if kind == TRY_TURN:
        ok, J, O, u, r, R = crease_circle(x, b, stick[b, k, j, 2], joints, bones, bone_r)
        point = crease_turn(base, O, u, r, alpha * step.dot(u.cross(base - O)) / r)
    else:
        point = push_out(x, b, point, bones, bone_r, 0.0)
    return point


@ti.func
def _chain_ends(x: ti.template(), b, k, r, n, na, nb, bx: ti.template()):
    """(p, q, node_p, node_q) of piece request r ≤ 2n (`_request`): the chain's
    piece r, or bridge point r − n's merged piece.  (`_restructure` needs these
    alone: its own `_request` calls inlined the trial points' code twice more,
    crease and `push_out` included.)"""
    p = vec3(0.0)
    q = vec3(0.0)
    node_p = -1
    node_q = -1
    if r <= n:
        p, node_p = chain_point(x, b, k, r, n, na, nb, bx)
        q, node_q = chain_point(x, b, k, r + 1, n, na, nb, bx)
    elif r <= 2 * n:
        p, node_p = chain_point(x, b, k, r - n - 1, n, na, nb, bx)
        q, node_q = chain_point(x, b, k, r - n + 1, n, na, nb, bx)
    return p, q, node_p, node_q


@ti.func
def _request(x: ti.template(), b, k, r, n, na, nb, bx: ti.template(), trial: ti.template(),
             stick: ti.template(), pc_num: ti.template(), joints: ti.template(),
             bones: ti.template(), bone_r: ti.template()):
    """(p, q, node_p, node_q, stick bone, stick side, crossing guess, its rim) of
    piece request r of string
    k's chain with n bridge points.  Requests 0 … n: the chain's pieces j → j+1;
    n+1 … 2n: the merged pieces j−1 → j+1 of bridge point j (lift-off);
    2n+1 … 14n, twelve per bridge point j: its two pieces from P_j ± h e_m
    towards P_{j−1} and P_{j+1} (central differences; on a crease, P_j turned
    ± h along it, for every m); 14n+1 … 24n, 2n per line-search trial t
    (`_trial_request`): every bridge point's two pieces from its trial point t
    (base + α step, ``trial``).  All pieces go through `piece` at this one place: Taichi
    inlines every call, and each `wrapped_segment` is ~40 s of compile."""
    p, q, node_p, node_q = _chain_ends(x, b, k, r, n, na, nb, bx)
    sb = -1
    ss = 0
    at = -1        # the piece whose last crossing is the guess (-1: none)
    if r <= n:
        sb = stick[b, k, r, 0]
        ss = stick[b, k, r, 1]
        at = r
    elif r <= 2 * n:
        sb = stick[b, k, r - n - 1, 0]
        ss = stick[b, k, r - n - 1, 1]
    else:
        j = 0
        side = 0
        if r <= 14 * n:
            f = r - 2 * n - 1          # 12 per bridge point: (m, sign, side)
            j = f // 12 + 1
            m = (f % 12) // 4
            sign = 1.0 - 2.0 * ((f % 4) // 2)
            side = f % 2
            e = vec3(0.0)
            e[m] = sign * FD_STEP
            p = _get_bridge(bx, b, k, j - 1) + e
            if stick[b, k, j, 2] >= 0:
                ok, J, O, u, rr, R = crease_circle(x, b, stick[b, k, j, 2], joints, bones,
                                                   bone_r)
                p = crease_turn(p - e, O, u, rr, sign * FD_STEP)
        else:
            f = r - 14 * n - 1         # 2n per trial t (`_trial_request`): (point, side)
            j = (f % (2 * n)) // 2 + 1
            side = f % 2
            p = _trial_point(x, b, k, j, f // (2 * n), trial, stick, joints, bones, bone_r)
        q, node_q = chain_point(x, b, k, j - 1 + 2 * side, n, na, nb, bx)
        # towards P_{j−1}: piece j−1 run backwards (the other sense of rotation)
        sb = stick[b, k, j - 1 + side, 0]
        ss = stick[b, k, j - 1 + side, 1] * (2 * side - 1)
        at = j - 1 + side
    guess = 0.0
    guess_rim = RIM_NONE
    if at >= 0:
        guess = pc_num[b, k, at, 4]
        guess_rim = ti.cast(pc_num[b, k, at, 5], ti.i32)
    return p, q, node_p, node_q, sb, ss, guess, guess_rim


@ti.func
def _evaluate(x: ti.template(), b, k, first, count, n, na, nb, bx: ti.template(),
              trial: ti.template(), stick: ti.template(), joints: ti.template(),
              bones: ti.template(),
              bone_r: ti.template(), pc_num: ti.template(), pc_int: ti.template(),
              pc_dir: ti.template()):
    """Piece requests first … first + count − 1 into the piece scratch: length,
    bone (and, for the chain's pieces, their held bone and side), lever, the
    directions it leaves its two ends in (pc_dir[…, 0:3] at its start, 3:6 at
    its end) and its straight ends; the chain's pieces keep their rim crossings."""
    for r in range(first, first + count):
        p, q, node_p, node_q, sb, ss, guess, guess_rim = _request(x, b, k, r, n, na, nb, bx,
                                                                  trial, stick, pc_num,
                                                                  joints, bones, bone_r)
        length, dp, dq, c, lev, sp, sq, side, phi, at = piece(x, b, p, q, node_p, node_q, sb,
                                                              ss, guess, guess_rim, bones,
                                                              bone_r)
        pc_num[b, k, r, 0] = length
        pc_int[b, k, r, 0] = c
        pc_num[b, k, r, 1] = lev
        for i in ti.static(range(3)):
            pc_dir[b, k, r, i] = dp[i]
            pc_dir[b, k, r, 3 + i] = dq[i]
        pc_num[b, k, r, 2] = sp
        pc_num[b, k, r, 3] = sq
        pc_num[b, k, r, 4] = phi
        pc_num[b, k, r, 5] = ti.cast(at, float)
        pc_int[b, k, r, 1] = side
        for i in ti.static(range(3)):   # (the line search's trial points: `_line_search`)
            pc_num[b, k, r, 6 + i] = p[i]
        if r <= n:   # the chain's pieces hold the bone and side they wrap
            stick[b, k, r, 0] = c
            stick[b, k, r, 1] = side


@ti.func
def _piece_cut(x: ti.template(), b, k, r, p, q, node_p, node_q, bones: ti.template(),
               bone_r: ti.template(), pc_int: ti.template(), pc_dir: ti.template(),
               pc_num: ti.template()):
    """(bone, u, v, s): a bone that a straight part u → v of piece r (from p to q)
    cuts, -1 for none, and the part's parameter s there.  (The chord, or a
    wrap's two straight ends in turn, through one `deepest_cut` call site:
    each is inlined.)"""
    c = pc_int[b, k, r, 0]
    u = p
    v = q
    cut = -1
    s = 0.0
    for part in range(2):
        if cut < 0 and (part == 0 or c >= 0):
            end_p = node_p
            end_q = node_q
            u = p
            v = q
            if c >= 0:
                if part == 0:
                    v = p + pc_num[b, k, r, 2] * _dir(pc_dir, b, k, r, 0)
                    end_q = -1
                else:
                    u = q + pc_num[b, k, r, 3] * _dir(pc_dir, b, k, r, 1)
                    end_p = -1
            cut, s = deepest_cut(x, b, u, v, c, end_p, end_q, bones, bone_r)
    return cut, u, v, s


@ti.func
def _restructure(x: ti.template(), b, k, n, na, nb, bx: ti.template(), trial: ti.template(),
                 stick: ti.template(), joints: ti.template(), bones: ti.template(),
                 bone_r: ti.template(), pc_num: ti.template(), pc_int: ti.template(),
                 pc_dir: ti.template()):
    """Remove one redundant bridge point, or insert one where a piece cuts a
    bone, or re-seat one (either on a crease where that is near one; requests
    0 … 2n evaluated); returns the new count and whether the chain changed.
    The chain's held bones and sides, and its points' creases, move with its
    pieces (``stick[…, j, :]``: piece j's bone, side, and the crease of the
    point it starts at)."""
    new_n = n
    changed = 0
    # requests n+1 … 2n first (lift-off: P_j whose neighbours' merged piece is
    # valid and no longer), then 0 … n (touch-down: a straight part of a piece
    # cuts another bone — or, where it leaves a bridge point on the bone its
    # other piece wraps, that point re-seated where the part leaves the bone:
    # `ti_tendon.paths._reseat_end`); one loop, so the piece's ends and cut
    # are inlined once
    for t in range(2 * n + 1):
        lifting = t < n
        j = ti.select(lifting, t + 1, t - n)
        r = ti.select(lifting, n + t + 1, t - n)
        if new_n == n and changed == 0:
            p, q, node_p, node_q = _chain_ends(x, b, k, r, n, na, nb, bx)
            cut, u, v, s = _piece_cut(x, b, k, r, p, q, node_p, node_q, bones, bone_r,
                                      pc_int, pc_dir, pc_num)
            if lifting:
                # lift-off is a wrap shrinking to nothing: one of the two pieces
                # straight (or both round one bone); a merge of two wraps round two
                # bones could carry the path across to the other side of one
                # (or one of them a wrap shrunk to nothing: `ti_tendon.paths.LIFT_ARC`)
                c0 = pc_int[b, k, j - 1, 0]
                c1 = pc_int[b, k, j, 0]
                lifts = c0 < 0 or c1 < 0 or c0 == c1
                if not lifts:
                    arc0 = pc_num[b, k, j - 1, 0] - pc_num[b, k, j - 1, 2] - pc_num[b, k, j - 1, 3]
                    arc1 = pc_num[b, k, j, 0] - pc_num[b, k, j, 2] - pc_num[b, k, j, 3]
                    lifts = arc0 <= LIFT_ARC * bone_r[b, c0] or arc1 <= LIFT_ARC * bone_r[b, c1]
                if lifts and cut < 0 and (pc_num[b, k, r, 0]
                                          <= (pc_num[b, k, j - 1, 0] + pc_num[b, k, j, 0])
                                          * (1.0 + 1e-12)):
                    stick[b, k, j - 1, 0] = pc_int[b, k, r, 0]
                    stick[b, k, j - 1, 1] = pc_int[b, k, r, 1]
                    for i in range(j, n):
                        _set_bridge(bx, b, k, i - 1, _get_bridge(bx, b, k, i))
                        for m in ti.static(range(3)):
                            stick[b, k, i, m] = stick[b, k, i + 1, m]
                    new_n = n - 1
            else:
                seat = -1
                if cut >= 0:   # (a point held on a crease is not re-seated)
                    if (j >= 1 and (u - p).norm() == 0.0 and pc_int[b, k, j - 1, 0] == cut
                            and stick[b, k, j, 2] < 0):
                        seat = j
                    elif (j + 1 <= n and (v - q).norm() == 0.0
                          and pc_int[b, k, j + 1, 0] == cut and stick[b, k, j + 1, 2] < 0):
                        seat = j + 1
                point = vec3(0.0)
                crease = -1
                if cut >= 0 and (seat >= 0 or n < MAX_BRIDGES):
                    # (one `push_out` call site for both: each is inlined)
                    at = u + s * (v - u)
                    if seat >= 0:
                        at = _leave(x, b, u, v, s, cut, seat == j + 1, bones, bone_r)
                    crease, on = near_crease(x, b, at, cut, joints, bones, bone_r)
                    if crease >= 0:
                        at = on
                    point = at   # (on a crease: on both bones' surfaces)
                    if crease < 0:
                        point = push_out(x, b, at, bones, bone_r, TOUCH_MARGIN)
                if seat >= 0:
                    _set_bridge(bx, b, k, seat - 1, point)
                    stick[b, k, seat, 2] = crease
                    changed = 1
                elif cut >= 0 and n < MAX_BRIDGES:
                    i = n
                    while i > j:    # P_{j+1} … P_n and their pieces move up one slot
                        _set_bridge(bx, b, k, i, _get_bridge(bx, b, k, i - 1))
                        for m in ti.static(range(3)):
                            stick[b, k, i + 1, m] = stick[b, k, i, m]
                        i -= 1
                    _set_bridge(bx, b, k, j, point)
                    # the half towards the new bone starts free
                    if pc_int[b, k, j, 0] >= 0 and (u - p).norm() == 0.0:
                        stick[b, k, j + 1, 0] = stick[b, k, j, 0]
                        stick[b, k, j + 1, 1] = stick[b, k, j, 1]
                        stick[b, k, j, 0] = -1
                        stick[b, k, j, 1] = 0
                    else:
                        stick[b, k, j + 1, 0] = -1
                        stick[b, k, j + 1, 1] = 0
                    stick[b, k, j + 1, 2] = crease
                    new_n = n + 1
    return new_n, changed | ti.select(new_n != n, 1, 0)


@ti.func
def _leave(x: ti.template(), b, u, v, s, c, backwards, bones: ti.template(),
           bone_r: ti.template()):
    """The point where the straight part u → v, inside bone c at parameter s,
    leaves it towards v (towards u if ``backwards``): bisection
    (`ti_tendon.paths._leave`)."""
    a = get3(x, b, bones[c, 0])
    e = get3(x, b, bones[c, 1])
    r = bone_r[b, c]
    inside = s
    outside = ti.select(backwards, 0.0, 1.0)
    for _ in range(LEAVE_STEPS):
        mid = 0.5 * (inside + outside)
        point = u + mid * (v - u)
        if (point - (a + bone_parameter(point, a, e, bones[c, 2]) * (e - a))).norm() < r:
            inside = mid
        else:
            outside = mid
    return u + outside * (v - u)


@ti.func
def _newton_step(b, k, n, j, bx: ti.template(), trial: ti.template(), pc_num: ti.template(),
                 pc_int: ti.template(), pc_dir: ti.template()):
    """Bridge point j's Newton step across its bridge (requests 0 … 14n
    evaluated) into ``trial`` (base, step): ∂L/∂P_j = −(d₁ + d₂) with d₁, d₂
    the directions its pieces leave it in; the Hessian by central differences
    of that gradient; along the bridge the length does not change, so that
    direction is stiffened away and the base is the bridge's middle."""
    P = _get_bridge(bx, b, k, j - 1)
    d1 = _dir(pc_dir, b, k, j - 1, 1)
    d2 = _dir(pc_dir, b, k, j, 0)
    g = -(d1 + d2)
    # the bridge: from the tangent point of the wrap before P to that of the wrap
    # after it, P itself where its piece is a chord (the chord's far end as the
    # bridge's end re-centred a point over the bone the chord ran along: mid-
    # metacarpal, where its next piece cut the bone's head — a touch-down, then
    # a lift-off, every sweep, on a sampled finger)
    t1 = P
    if pc_int[b, k, j - 1, 0] >= 0:
        t1 = P + pc_num[b, k, j - 1, 3] * d1
    t2 = P
    if pc_int[b, k, j, 0] >= 0:
        t2 = P + pc_num[b, k, j, 2] * d2
    along = d2
    if (t2 - t1).norm() > 1e-9:
        along = (t2 - t1).normalized()
    # the Hessian by central differences of the exact gradient (requests
    # 2n+1 … 14n); along the bridge the length does not change, so that
    # direction is stiffened away
    H = ti.Matrix.zero(float, 3, 3)
    first = 2 * n + 1 + 12 * (j - 1)
    for m in ti.static(range(3)):
        for side in ti.static(range(2)):
            plus = first + 4 * m + side
            minus = plus + 2
            for r in ti.static(range(3)):
                H[r, m] -= (pc_dir[b, k, plus, r] - pc_dir[b, k, minus, r]) / (2.0 * FD_STEP)
    H = 0.5 * (H + H.transpose())
    trace = ti.abs(H[0, 0]) + ti.abs(H[1, 1]) + ti.abs(H[2, 2])
    eye = ti.Matrix.identity(float, 3)
    H += trace * along.outer_product(along) + 1e-9 * trace * eye
    if not (H[0, 0] > 0.0 and H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0] > 0.0
            and H.determinant() > 0.0):
        # rough where a piece crosses a rim: the geometric stiffness of the
        # two straight ends, (I − d dᵀ)/s each, instead
        s1 = ti.max(pc_num[b, k, j - 1, 3], 1e-6)
        s2 = ti.max(pc_num[b, k, j, 2], 1e-6)
        H = ((eye - d1.outer_product(d1)) / s1 + (eye - d2.outer_product(d2)) / s2
             + along.outer_product(along) / ti.min(s1, s2))
    step = -solve_sym3(H, g)
    cap = 0.5 * ti.min(pc_num[b, k, j - 1, 0], pc_num[b, k, j, 0])
    if step.norm() > cap:
        step *= cap / step.norm()
    # the base: moved to the bridge's middle along the bridge only (re-centred on
    # the midpoint itself, the step taken at P did not fit it: |∇L| fell by
    # ~0.6 a step on the flexed finger; along it only, quadratically)
    base = P + (0.5 * (t1 + t2) - P).dot(along) * along
    _set_trial(trial, b, k, j, base, step, TRY_FREE)


@ti.func
def _set_trial(trial: ti.template(), b, k, j, base, step, kind):
    for c in ti.static(range(3)):
        trial[b, k, j - 1, c] = base[c]
        trial[b, k, j - 1, 3 + c] = step[c]
    trial[b, k, j - 1, 6] = ti.cast(kind, float)
    trial[b, k, j - 1, 7] = 0.0     # searching (`_line_search`)
    trial[b, k, j - 1, 8] = -1.0    # no shorter trial yet


@ti.func
def crease_slope(X, O, u, r, d1, d2):
    """dL/ds of a point X on a crease (s along the circle, `crease_turn`'s sense)
    whose pieces leave it in directions d1, d2."""
    return -(d1 + d2).dot(u.cross(X - O)) / r


@ti.func
def _crease_step(x: ti.template(), b, k, n, j, bx: ti.template(), trial: ti.template(),
                 stick: ti.template(), joints: ti.template(), bones: ti.template(),
                 bone_r: ti.template(), pc_num: ti.template(), pc_dir: ti.template()):
    """Bridge point j on a crease: its Newton step along the circle into
    ``trial`` (requests 0 … 14n evaluated; the curvature by central differences
    of the slope), or — where the string pulls it off either bone (the normal
    part of d₁ + d₂ on the two bones' normals, a multiplier above
    `CREASE_EXIT`) — its release as a free point, along that pull."""
    X = _get_bridge(bx, b, k, j - 1)
    ok, J, O, u, r, R = crease_circle(x, b, stick[b, k, j, 2], joints, bones, bone_r)
    d1 = _dir(pc_dir, b, k, j - 1, 1)
    d2 = _dir(pc_dir, b, k, j, 0)
    slope, c_big, c_small = crease_balance(X, J, O, u, r, R, d1, d2)
    first = 2 * n + 1 + 12 * (j - 1)    # m = 0: turned by +h (sides 0, 1), then by −h
    plus = crease_turn(X, O, u, r, FD_STEP)
    minus = crease_turn(X, O, u, r, -FD_STEP)
    curv = (crease_slope(plus, O, u, r, _dir(pc_dir, b, k, first, 0),
                         _dir(pc_dir, b, k, first + 1, 0))
            - crease_slope(minus, O, u, r, _dir(pc_dir, b, k, first + 2, 0),
                           _dir(pc_dir, b, k, first + 3, 0))) / (2.0 * FD_STEP)
    ds = -CREASE_STEP * r * ti.math.sign(slope)
    if curv > 1e-12 / r:
        ds = -slope / curv
    cap = ti.min(CREASE_CAP * r, 0.5 * ti.min(pc_num[b, k, j - 1, 0], pc_num[b, k, j, 0]))
    ds = ti.math.clamp(ds, -cap, cap)
    tangent = u.cross(X - O) / r
    step = ds * tangent
    kind = TRY_TURN
    # (balanced along the circle first: at the stalled transverse band's first
    # crease point the pull was 0.06, but every release 0.1–0.0125 r off was
    # longer or cut the metacarpal until the point had turned 0.4 mm along)
    if ti.abs(slope) <= CREASE_SETTLED and ti.max(c_big, c_small) > CREASE_EXIT:
        # released along the pull, 0.01 r … 1e-5 r off (`_trial_point`)
        pull = d1 + d2
        pull -= pull.dot(tangent) * tangent
        n_big = (X - J) / R
        n_small = (X - O) / r
        if c_big <= 0.0:     # pressed on the big bone: slide off along it
            pull -= pull.dot(n_big) * n_big
        elif c_small <= 0.0:
            pull -= pull.dot(n_small) * n_small
        if pull.norm() > 0.0:
            step = 0.01 * r * pull.normalized()
            kind = TRY_RELEASE
    _set_trial(trial, b, k, j, X, step, kind)


@ti.func
def crease_balance(X, J, O, u, r, R, d1, d2):
    """(dL/ds, c_big, c_small) of a point X on a crease whose pieces leave it in
    d1, d2: the slope along the circle, and the normal part of the pull d₁ + d₂
    as c_big n_big + c_small n_small on the two bones' outward normals (positive:
    pulled off that bone)."""
    slope = crease_slope(X, O, u, r, d1, d2)
    tangent = u.cross(X - O) / r
    pull = d1 + d2
    pull -= pull.dot(tangent) * tangent
    n_big = (X - J) / R
    n_small = (X - O) / r
    a12 = n_big.dot(n_small)
    det = ti.max(1.0 - a12 * a12, 1e-300)
    c_big = (pull.dot(n_big) - a12 * pull.dot(n_small)) / det
    c_small = (pull.dot(n_small) - a12 * pull.dot(n_big)) / det
    return slope, c_big, c_small


@ti.func
def _trial_request(n, j, t):
    """The piece request of bridge point j's trial t, towards P_{j−1} (+1: towards
    P_{j+1}): trial-major, so one trial of every point is one run of requests."""
    return 14 * n + 1 + 2 * n * t + 2 * (j - 1)


@ti.func
def _line_search(x: ti.template(), b, k, n, j, t, na, nb, bx: ti.template(),
                 trial: ti.template(), bones: ti.template(), bone_r: ti.template(),
                 pc_num: ti.template(), pc_int: ti.template(), pc_dir: ti.template()):
    """Trial t of bridge point j's line search (its pieces evaluated; steps 1,
    1/2, 1/4, 1/8, then the bridge's middle alone, one trial a phase of
    `shortest_path`, while the point is searching: ``trial[…, 7]`` 0): the
    first trial that shortens its two pieces and leaves neither cutting
    another bone is taken (``trial[…, 7]`` = 1 + t) — failing that, after the
    last, the first that shortens them (``trial[…, 8]``; the touch-down
    follows); else the point stays (`_take_trial` moves it, after every
    point's search, so all are judged against the same neighbours: moved at
    once, a crease fixture's second point was judged against its first's new
    place and never settled).  (Judged by length alone, a lateral band's point
    over a flexed PIP was moved to where its next piece ran through the
    proximal phalanx — shorter, and invalid: a touch-down, a lift-off and the
    same move again, every sweep.  With valid trials only, points whose every
    shorter trial cuts a bone stalled: `study robustness --samples 16`
    converged less often, 75–88 % of samples per variant against 81–94 %.)  A
    point on a crease takes valid trials only.  (All five trials evaluated at
    once, before the first was judged, cost 10 pieces where the Newton step,
    taken whole, needs 2.)"""
    now = pc_num[b, k, j - 1, 0] + pc_num[b, k, j, 0]
    first = _trial_request(n, j, t)
    if pc_num[b, k, first, 0] + pc_num[b, k, first + 1, 0] < now * (1.0 - 1e-15):
        point = vec3(pc_num[b, k, first, 6], pc_num[b, k, first, 7], pc_num[b, k, first, 8])
        if trial[b, k, j - 1, 8] < 0.0 and ti.cast(trial[b, k, j - 1, 6], ti.i32) == TRY_FREE:
            trial[b, k, j - 1, 8] = ti.cast(t, float)
        cuts = 0
        for side in range(2):
            q, node_q = chain_point(x, b, k, j - 1 + 2 * side, n, na, nb, bx)
            cut, u, v, s = _piece_cut(x, b, k, first + side, point, q, -1, node_q, bones,
                                      bone_r, pc_int, pc_dir, pc_num)
            if cut >= 0:
                cuts += 1
        if cuts == 0:
            trial[b, k, j - 1, 7] = ti.cast(1 + t, float)


@ti.func
def _take_trial(b, k, n, j, bx: ti.template(), trial: ti.template(), stick: ti.template(),
                pc_num: ti.template()):
    """Bridge point j to the trial its line search took (`_line_search`), or to its
    first shorter one; returns 1 if it moved.  A crease point released leaves
    its crease."""
    taken = ti.cast(trial[b, k, j - 1, 7], ti.i32) - 1
    if taken < 0:
        taken = ti.cast(trial[b, k, j - 1, 8], ti.i32)
    elif ti.cast(trial[b, k, j - 1, 6], ti.i32) == TRY_RELEASE:
        stick[b, k, j, 2] = -1
    if taken >= 0:
        r = _trial_request(n, j, taken)
        _set_bridge(bx, b, k, j - 1, vec3(pc_num[b, k, r, 6], pc_num[b, k, r, 7],
                                           pc_num[b, k, r, 8]))
    return ti.select(taken >= 0, 1, 0)


@ti.func
def _forget_crossings(pc_num: ti.template(), b, k):
    """The chain's pieces search their rim crossings afresh (they moved)."""
    for j in range(MAX_BRIDGES + 1):
        pc_num[b, k, j, 5] = ti.cast(RIM_NONE, float)


@ti.func
def shortest_path(x: ti.template(), b, k, na, nb, n_iter, bx: ti.template(), bn: ti.template(),
                  trial: ti.template(), stick: ti.template(), joints: ti.template(),
                  bones: ti.template(), bone_r: ti.template(), pc_num: ti.template(),
                  pc_int: ti.template(), pc_dir: ti.template()):
    """Up to ``n_iter`` iterations of string k's path (network b, ends na → nb),
    from its bridge points ``bx``/``bn``; leaves the chain's pieces in scratch
    slots 0 … n and returns (length, |∇L| max over bridge points, n).  A point
    on a crease counts its slope along the circle; one that the string pulls
    off a bone is released where that is shorter and valid, else it stays (a
    release may cut a bone: the sampled transverse band along the MCP's
    groove, pulled off the proximal phalanx by 0.002 T at two crease points,
    each release cutting the metacarpal)."""
    total = 0.0
    gmax = 0.0
    n_eval = bn[b, k]
    for j in range(1, n_eval + 1):   # points on creases follow their bones
        ok, J, O, u, r, R = crease_circle(x, b, stick[b, k, j, 2], joints, bones, bone_r)
        if ok:
            _set_bridge(bx, b, k, j - 1, crease_project(_get_bridge(bx, b, k, j - 1), O, u, r))
        else:
            stick[b, k, j, 2] = -1
    # a path stalled far from shortest (|∇L| above `RESTART_GRAD`, no
    # restructure, and no trial shortening it or the iterations gaining under
    # `CRAWL` × |∇L| × L: the transverse band's point by the MCP crease gained
    # 3.5e-9 mm an iteration at |∇L| = 0.083) is tried afresh from its chord,
    # the fresh one kept where it ends valid and shorter (attempt 1; else the
    # stalled one is restored and evaluated once more, attempt 2) — how a
    # point stalled on one bone beside another's crease finds the crease.  The
    # attempts are a state of the one iteration loop: as an outer loop round
    # it they cost 13 s of a small model's cold compile.
    keep_x = ti.Matrix.zero(float, MAX_BRIDGES, 3)
    keep_stick = ti.Matrix.zero(ti.i32, MAX_BRIDGES + 1, 3)
    keep_n = 0
    kept_total = 0.0
    changed_last = 0
    attempt = 0
    start = 0
    limit = n_iter
    first_total = 0.0
    restructured = 0
    for it in range(2 * n_iter + 1):
        if it - start >= limit:
            break
        n = bn[b, k]
        n_eval = n
        moving = 0
        moved = 0
        searching = 0   # bridge points whose line search goes on (`_line_search`)
        # phases: 0 the chain's pieces, 1 the central differences, 2 … the line
        # search's trials one at a time (one `_evaluate` call site: see `_request`)
        for phase in range(2 + LINE_STEPS):
            first = 0
            count = 2 * n + 1
            if phase == 1:
                first = 2 * n + 1
                count = 12 * n * moving
            elif phase >= 2:
                first = _trial_request(n, 1, phase - 2)
                count = 2 * n * ti.select(searching > 0, 1, 0)
            _evaluate(x, b, k, first, count, n, na, nb, bx, trial, stick, joints, bones, bone_r,
                      pc_num, pc_int, pc_dir)
            if phase == 0:
                total = 0.0
                for j in range(n + 1):
                    total += pc_num[b, k, j, 0]
                if it == start:
                    first_total = total
                gmax = 0.0
                release = 0    # a point settled on its crease that the string pulls off
                for j in range(1, n + 1):
                    d1 = _dir(pc_dir, b, k, j - 1, 1)
                    d2 = _dir(pc_dir, b, k, j, 0)
                    g = (d1 + d2).norm()
                    ok, J, O, u, r, R = crease_circle(x, b, stick[b, k, j, 2], joints, bones,
                                                      bone_r)
                    if ok:
                        slope, c_big, c_small = crease_balance(_get_bridge(bx, b, k, j - 1), J,
                                                               O, u, r, R, d1, d2)
                        g = ti.abs(slope)
                        if g <= CREASE_SETTLED and ti.max(c_big, c_small) > CREASE_EXIT:
                            release = 1
                    gmax = ti.max(gmax, g)
                new_n, changed = _restructure(x, b, k, n, na, nb, bx, trial, stick, joints,
                                              bones, bone_r, pc_num, pc_int, pc_dir)
                changed_last = changed
                restructured |= changed
                if changed != 0:
                    bn[b, k] = new_n
                    _forget_crossings(pc_num, b, k)   # the pieces moved: search afresh
                    gmax = 1.0
                elif gmax > PATH_TOL or release != 0:
                    moving = 1
            elif phase == 1 and moving != 0:
                for j in range(1, n + 1):
                    if stick[b, k, j, 2] >= 0:
                        _crease_step(x, b, k, n, j, bx, trial, stick, joints, bones, bone_r,
                                     pc_num, pc_dir)
                    else:
                        _newton_step(b, k, n, j, bx, trial, pc_num, pc_int, pc_dir)
                searching = n
            elif searching > 0:
                searching = 0
                for j in range(1, n + 1):
                    if trial[b, k, j - 1, 7] == 0.0:
                        _line_search(x, b, k, n, j, phase - 2, na, nb, bx, trial, bones, bone_r,
                                     pc_num, pc_int, pc_dir)
                        if trial[b, k, j - 1, 7] == 0.0:
                            searching += 1
        if moving != 0:
            for j in range(1, n + 1):
                moved += _take_trial(b, k, n, j, bx, trial, stick, pc_num)
        # shortest, or as short as the length can tell: no trial shortened it
        # (|∇L| ~ 5e-8 on the finger, where a step gains < 1e-15 of the length),
        # and another iteration would repeat this one
        stalled = 0
        ends = 0
        if gmax <= PATH_TOL or (moving != 0 and moved == 0):
            stalled = moving
            ends = 1
        elif it - start == limit - 1:
            ends = 1
            if it > start and first_total - total < CRAWL * gmax * total:
                stalled = 1
        if ends != 0:
            if attempt == 0 and stalled != 0 and restructured == 0 and gmax > RESTART_GRAD \
                    and bn[b, k] > 0:
                keep_n = bn[b, k]
                kept_total = total
                for i in ti.static(range(MAX_BRIDGES)):
                    for c in ti.static(range(3)):
                        keep_x[i, c] = bx[b, k, i, c]
                for i in ti.static(range(MAX_BRIDGES + 1)):
                    for c in ti.static(range(3)):
                        keep_stick[i, c] = stick[b, k, i, c]
                bn[b, k] = 0
                stick[b, k, 0, 0] = -1
                stick[b, k, 0, 1] = 0
                _forget_crossings(pc_num, b, k)
                attempt = 1
                limit = n_iter
            elif attempt == 1 and not (changed_last == 0
                                       and total < kept_total * (1.0 - 1e-12)):
                bn[b, k] = keep_n
                for i in ti.static(range(MAX_BRIDGES)):
                    for c in ti.static(range(3)):
                        bx[b, k, i, c] = keep_x[i, c]
                for i in ti.static(range(MAX_BRIDGES + 1)):
                    for c in ti.static(range(3)):
                        stick[b, k, i, c] = keep_stick[i, c]
                _forget_crossings(pc_num, b, k)
                attempt = 2
                limit = 1
            else:
                limit = 0
            start = it + 1
            first_total = 0.0
            restructured = 0
    return total, gmax, n_eval

"""Exact strings (issue 19), written once (NumPy): a string's locally shortest
path from its first node to its last over several capsules (`string_path`:
bridge points between the bones it wraps, each piece between two of them a
`ti_tendon.wrapping.wrapped_segment`), and points along it (`path_points`).
Units: mm.

The ``ti.func`` twin is `ti_tendon.kernels.paths.shortest_path`, tested against
this module (tests/test_physics.py, tests/test_wrap.py).
"""
from __future__ import annotations

import numpy as np

from .physics import CAPSULE, bone_surface_point, cross3
from .wrapping import bone_axis, bone_cut, bone_wrap, bone_wrap_points, rim_frame

# --- exact strings (issue 19): a string's shortest path over several bones -------------
MAX_BRIDGES = 3         # bridge points per string (kernels/paths.py)
PATH_TOL = 1e-9         # |∇L| below which a path is shortest (dimensionless)
CUT_EPS = 1e-9          # a straight piece deeper than CUT_EPS · r in a bone cuts it
FD_STEP = 1e-5          # mm, central differences of the length's gradient
TOUCH_MARGIN = 0.05     # a bridge point inserted at a cut starts this × r off the bone
# A wrap whose arc is under LIFT_ARC × its radius (an angle of 0.01 rad) has
# shrunk to nothing: its bridge point may lift off even where the next piece
# wraps another bone.  (A diagonal band in an extended sampled finger kept a
# 0.006 mm wrap on the metacarpal, r = 10 mm, before its wrap on the proximal
# phalanx: the merged piece was 0.034 mm shorter and valid, |∇L| stayed 0.13.)
LIFT_ARC = 1e-2
LEAVE_STEPS = 40        # bisection steps of where a straight part leaves a bone (`_leave`)
# Crease points: a bridge point held on the concave crease of two bones that
# share a node (`crease_circle`), where a free point cannot rest (a transverse
# band over an extended MCP stalled at |∇L| = 0.08, blocked by the other bone
# 0.1 mm away).  A touch-down within CREASE_ENTER × r of a crease enters it; a
# crease point is stepped along its circle (1-D Newton; where the curvature is
# not positive, CREASE_STEP × r downhill; at most CREASE_CAP × r a step), and
# released as a free point where, settled along its circle (|dL/ds| under
# CREASE_SETTLED), the string pulls it off either bone by more than CREASE_EXIT
# (of the two normals' multipliers, × T) and that is shorter.
CREASE_ENTER = 0.25
CREASE_EXIT = 1e-7
CREASE_SETTLED = 1e-6
RESTART_GRAD = 1e-3     # |∇L| a path may stall at before it is tried afresh from its chord
CRAWL = 1e-6            # … or crawl at: iterations gaining under CRAWL × |∇L| × its length
CREASE_STEP = 0.05
CREASE_CAP = 0.5


def string_piece(p, q, capsules, skip=(), stick=(-1, 0)):
    """The shortest path p → q round at most one capsule: the chord, or the
    `wrapped_segment` round the capsule its chord bends most around.  Returns
    ``(length, dir_p, dir_q, capsule, lever_t, tangent_p, tangent_q)``
    (capsule -1: the chord).  ``capsules``: a list of (a, b, radius) or (a, b,
    radius, kind) (`ti_tendon.physics.SHAPES`; capsule when left out); capsules
    whose index is in ``skip`` are no obstacle."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    length = float(np.linalg.norm(d))
    best = (length, d / max(length, 1e-300), -d / max(length, 1e-300), -1, 0.0, p, q)
    for c, (a, b, r, *shape) in enumerate(capsules):
        if c in skip or r <= 0 or length <= 1e-9:
            continue
        lw, dp, dq, lev, tp, tq, wraps = bone_wrap(p, q, a, b, r,
                                                   stick[1] if c == stick[0] else 0, *shape)
        if wraps and (lw > best[0] or best[3] < 0):   # (the first wrap even at a tie: kernel)
            best = (lw, dp, dq, c, lev, tp, tq)
    return best


def piece_side(p, pc, capsules) -> int:
    """The sense of rotation (±1) of piece ``pc`` from p about its capsule's axis
    (0 for the chord, and for a wrap on one end sphere alone): what a
    warm-started path holds it to.  (Only a wrap on the cylinder has a sense
    to hold: a sphere wrap's held sense sent a piece whose chord had just left
    the bone round the cylinder and across the rim instead — the finger's
    central band from C1 on the metacarpal's head, 39.1 mm for a 25.4 mm
    chord, once in every ~150 sweeps: a limit cycle of a flexed sampled
    finger at 0.5–16 N.)"""
    if pc[3] < 0:
        return 0
    a, b, r, *shape = capsules[pc[3]]
    a, b = bone_axis(np.asarray(p, float), pc[6], np.asarray(a, float), np.asarray(b, float),
                     r, *shape)[:2]   # (the capsule standing for its kind)
    axl = float(np.linalg.norm(b - a))
    if axl <= 0.0:   # a sphere: nothing to hold
        return 0
    axis = (b - a) / np.linalg.norm(b - a)
    zp, zq = (pc[5] - a) @ axis, (pc[6] - a) @ axis
    if (zp <= 0.0 and zq <= 0.0) or (zp >= axl and zq >= axl):
        return 0
    return 1 if cross3(np.asarray(p) - a, pc[1]) @ axis > 0 else -1


def deepest_cut(p, q, capsules, skip=()):
    """(capsule, s): the capsule (index not in ``skip``) that the straight segment
    p → q enters deepest, -1 for none, and the segment parameter s there."""
    worst, s_worst, gap_worst = -1, 0.0, 0.0
    for c, (a, b, r, *shape) in enumerate(capsules):
        if c in skip or r <= 0:
            continue
        s, t, gap = bone_cut(p, q, a, b, r, *shape)
        # (a cut at an end is the end lying on the bone: a node in contact)
        if gap < -CUT_EPS * r and gap < gap_worst and 1e-6 < s < 1.0 - 1e-6:
            worst, s_worst, gap_worst = c, s, gap
    return worst, s_worst


def _push_out(p, capsules, margin=0.0):
    for _ in range(2):
        for a, b, r, *shape in capsules:
            s, n, dist = bone_surface_point(p, a, b, r, *shape)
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


def _reseat_end(j, n, pcs, cut, u, v, nodes) -> int:
    """The chain index of the bridge point that a straight part u → v of piece
    j, cutting capsule ``cut``, starts or ends at, where its other piece wraps
    that same capsule: the point sits on that capsule and its straight part
    leaves it inwards (-1: none — a new obstacle, a touch-down).  (The line
    search pushes trials onto the surface; a lateral band's bridge point by a
    flexed PIP, pushed onto the proximal phalanx that its first piece wraps,
    sent its second piece's straight part 0.37 mm into that bone: every
    shorter trial cut it, and inserted points were lifted off again.)"""
    if j >= 1 and np.array_equal(u, nodes[j]) and pcs[j - 1][3] == cut:
        return j
    if j + 1 <= n and np.array_equal(v, nodes[j + 1]) and pcs[j + 1][3] == cut:
        return j + 1
    return -1


def _leave(u, v, s, capsule, backwards):
    """The point where the straight part u → v, inside ``capsule`` at
    parameter s, leaves it towards v (towards u if ``backwards``): bisection."""
    a, b, r = (np.asarray(capsule[0], float), np.asarray(capsule[1], float), capsule[2])
    inside, outside = s, (0.0 if backwards else 1.0)
    for _ in range(LEAVE_STEPS):
        mid = 0.5 * (inside + outside)
        if bone_surface_point(u + mid * (v - u), a, b, r, *capsule[3:])[2] < r:
            inside = mid
        else:
            outside = mid
    return u + outside * (v - u)


def _arc(pc, p, q) -> float:
    """The length (mm) of piece ``pc``'s arc on its capsule: all but its
    straight ends (0 for a chord)."""
    return pc[0] - float(np.linalg.norm(pc[5] - p)) - float(np.linalg.norm(pc[6] - q))


def crease_circles(capsules) -> list:
    """The concave creases of ``capsules`` ((a, b, radius) each): for two that
    share an end point J with radii R > r, where the smaller one's cylinder
    meets the larger one's end sphere — the circle of radius r about
    O = J + h u, h = sqrt(R² − r²), in the plane normal to u (the smaller
    capsule's axis away from J).  Rows (big, small, J, O, u, r, R); none for equal
    radii or a capsule shorter than h, and none with an obstacle of another kind
    (a 4th entry other than `CAPSULE`; kernel: `crease_circle`)."""
    out = []
    capsule = [len(c) < 4 or c[3] == CAPSULE for c in capsules]
    for i in range(len(capsules)):
        for j in range(i + 1, len(capsules)):
            if not (capsule[i] and capsule[j]):
                continue
            for J in (capsules[i][0], capsules[i][1]):
                if not any(np.array_equal(J, e) for e in capsules[j][:2]):
                    continue
                big, small = (i, j) if capsules[i][2] > capsules[j][2] else (j, i)
                R, r = capsules[big][2], capsules[small][2]
                ends = capsules[small]
                far = np.asarray(ends[1] if np.array_equal(ends[0], J) else ends[0], float)
                J = np.asarray(J, float)
                length = float(np.linalg.norm(far - J))
                if r <= 0 or R - r <= 1e-9 * R or length <= 0:
                    continue
                u = (far - J) / length
                h = float(np.sqrt(R * R - r * r))
                if h < length:
                    out.append((big, small, J, J + h * u, u, r, R))
    return out


def joint_crease(positions, bone_nodes, radii, joint):
    """The `crease_circles` row of a model's bone pair ``joint`` (bone, bone,
    node: `ti_tendon.model.bone_joints`) with big and small as bone indices,
    None where it has none (the kernel's `crease_circle`)."""
    i, j = int(joint[0]), int(joint[1])
    if i < 0:
        return None
    caps = [(positions[bone_nodes[c][0]], positions[bone_nodes[c][1]], radii[c]) for c in (i, j)]
    rows = crease_circles(caps)
    return ((i, j)[rows[0][0]], (i, j)[rows[0][1]]) + tuple(rows[0][2:]) if rows else None


def crease_project(p, crease):
    """The point of a crease circle (`crease_circles` row) nearest p."""
    O, u, r = crease[3], crease[4], crease[5]
    d = np.asarray(p, float) - O
    d = d - (d @ u) * u
    if np.linalg.norm(d) <= 1e-12 * r:   # (p on the axis: any point of the circle)
        d = rim_frame(u)[0]
    return O + r * d / np.linalg.norm(d)


def crease_turn(X, crease, ds):
    """The point of the crease circle ``ds`` mm along it from its point X, positive
    in the sense of u × (X − O)."""
    O, u, r = crease[3], crease[4], crease[5]
    e1 = (np.asarray(X, float) - O) / r
    return O + r * (np.cos(ds / r) * e1 + np.sin(ds / r) * cross3(u, e1))


def crease_frame(X, crease):
    """(tangent, n_big, n_small) at a point X of a crease circle: the unit
    tangent (`crease_turn`'s sense) and the two capsules' outward normals."""
    J, O, u, r, R = crease[2], crease[3], crease[4], crease[5], crease[6]
    return cross3(u, X - O) / r, (X - J) / R, (X - O) / r


def crease_balance(X, crease, d1, d2):
    """(dL/ds, c_big, c_small) of a point X on a crease whose two pieces leave it
    in directions d1, d2: the slope along the circle (`crease_turn`'s sense),
    and the normal part of the pull d₁ + d₂ as c_big n_big + c_small n_small on
    the two capsules' outward normals (positive: pulled off that capsule)."""
    tangent, n_big, n_small = crease_frame(X, crease)
    pull = np.asarray(d1) + np.asarray(d2)
    slope = -float(pull @ tangent)
    pull = pull - (pull @ tangent) * tangent
    a12 = float(n_big @ n_small)
    det = max(1.0 - a12 * a12, 1e-300)
    return (slope, float(pull @ n_big - a12 * (pull @ n_small)) / det,
            float(pull @ n_small - a12 * (pull @ n_big)) / det)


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
    capsule (touch-down; on a crease, `crease_circles`, where the cut is within
    `CREASE_ENTER` × r of one), moved by Newton across their bridge and
    re-centred on it, or along their crease (and released from it where the
    string pulls them off and that is shorter and valid).  A path that ends
    stalled (|∇L| > `RESTART_GRAD`, see `_iterate`) is tried afresh from its chord and the fresh
    one kept where it is valid and shorter.  ``bridges``: a warm start (free
    points); ``skip_a``/``skip_b``: capsules
    that are no obstacle to the pieces at a / b (a string tied to a bone's node).

    Returns ``(length, pieces, bridges, gradient, creases)``: mm; the pieces
    (`string_piece` tuples, in order); the bridge points (n, 3); the largest
    |∂L/∂P| over them (dimensionless; ~1e-8 at best where a piece crosses a
    capsule's rim, see `wrapped_segment`; along the circle for a point on a
    crease); each point's crease."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    crs = crease_circles(capsules)
    skip_a, skip_b = set(skip_a), set(skip_b)
    pts = [np.asarray(p, float) for p in bridges]
    ids = [-1] * len(pts)
    gmax, changed, total, stalled = _iterate(a, b, capsules, crs, pts, ids, skip_a, skip_b,
                                             max_iter)
    if stalled and gmax > RESTART_GRAD and pts:
        fresh, fresh_ids = [], []
        g2, changed2, total2, _ = _iterate(a, b, capsules, crs, fresh, fresh_ids, skip_a,
                                           skip_b, max_iter)
        if not changed2 and total2 < total * (1.0 - 1e-12):
            pts, ids, gmax = fresh, fresh_ids, g2
        else:   # the stalled path kept: one more iteration (its points move on)
            gmax = _iterate(a, b, capsules, crs, pts, ids, skip_a, skip_b, 1)[0]
    pcs = _chain_pieces(a, b, pts, capsules, skip_a, skip_b)
    return sum(pc[0] for pc in pcs), pcs, np.array(pts).reshape(-1, 3), gmax, list(ids)


def _chain_pieces(a, b, pts, capsules, skip_a, skip_b):
    """The pieces (`string_piece`) of the chain a → ``pts`` → b, a capsule in
    ``skip_a``/``skip_b`` no obstacle to the piece at a / b."""
    nodes = [a] + list(pts) + [b]
    skips = [skip_a] + [set()] * len(pts) + [skip_b]
    return [string_piece(nodes[j], nodes[j + 1], capsules, skips[j] | skips[j + 1])
            for j in range(len(nodes) - 1)]


def _near_crease(p, c, crs):
    """(crease, X): the crease of capsule c nearest p within `CREASE_ENTER` × its
    radius (-1: none) and its point X nearest p."""
    best, nearest, X = -1, CREASE_ENTER, p
    for k, cr in enumerate(crs):
        if c in (cr[0], cr[1]):
            on = crease_project(p, cr)
            if np.linalg.norm(p - on) < nearest * cr[5]:
                best, nearest, X = k, float(np.linalg.norm(p - on)) / cr[5], on
    return best, X


def _iterate(a, b, capsules, crs, pts, ids, skip_a, skip_b, max_iter):
    """`string_path`'s iterations on the bridge points ``pts`` and their creases
    ``ids`` (both changed in place); returns (|∇L|, whether the last iteration
    restructured, the length then, whether it stalled: no restructure, and no
    trial shortening it or the iterations gaining under `CRAWL` × |∇L| × L)."""
    def chain():
        return [a] + pts + [b], [skip_a] + [set()] * len(pts) + [skip_b]

    def evaluate():
        return _chain_pieces(a, b, pts, capsules, skip_a, skip_b)

    def valid(trial, j, nodes, skips):
        """(length, valid) of bridge point j's two pieces from ``trial``."""
        back = string_piece(trial, nodes[j - 1], capsules)
        ahead = string_piece(trial, nodes[j + 1], capsules)
        return back[0] + ahead[0], (
            _piece_cut(back, trial, nodes[j - 1], capsules, set(), skips[j - 1])[0] < 0
            and _piece_cut(ahead, trial, nodes[j + 1], capsules, set(), skips[j + 1])[0] < 0)

    gmax, changed, total, first, restructured = 0.0, False, 0.0, 0.0, False
    for it in range(max_iter):
        nodes, skips = chain()
        pcs = evaluate()
        total = sum(pc[0] for pc in pcs)
        first = total if it == 0 else first
        changed = False
        for j in range(1, len(pts) + 1):      # lift-off
            skip = skips[j - 1] | skips[j + 1]
            m = string_piece(nodes[j - 1], nodes[j + 1], capsules, skip)
            cut = _piece_cut(m, nodes[j - 1], nodes[j + 1], capsules, skips[j - 1],
                             skips[j + 1])[0]
            c0, c1 = pcs[j - 1][3], pcs[j][3]   # lift-off: a wrap shrunk to nothing
            lifts = (c0 < 0 or c1 < 0 or c0 == c1
                     or _arc(pcs[j - 1], nodes[j - 1], nodes[j]) <= LIFT_ARC * capsules[c0][2]
                     or _arc(pcs[j], nodes[j], nodes[j + 1]) <= LIFT_ARC * capsules[c1][2])
            if lifts and cut < 0 and m[0] <= (pcs[j - 1][0] + pcs[j][0]) * (1.0 + 1e-12):
                del pts[j - 1]
                del ids[j - 1]
                changed = True
                break
        if not changed:   # touch-down (or a bridge point re-seated)
            for j, pc in enumerate(pcs):
                cut, u, v, s = _piece_cut(pc, nodes[j], nodes[j + 1], capsules, skips[j],
                                          skips[j + 1])
                if cut < 0:
                    continue
                # (re-seated or new, a point near a crease goes on it: a point
                # released from the sampled transverse band's crease, re-seated
                # 0.05 r off the metacarpal, let the other lift off, and the
                # path stalled 0.015 mm longer)
                seat = _reseat_end(j, len(pts), pcs, cut, u, v, nodes)
                if seat >= 0 and ids[seat - 1] < 0:   # (a point held on a crease stays)
                    at = _leave(u, v, s, capsules[cut], seat == j + 1)
                    crease, on = _near_crease(at, cut, crs)
                    pts[seat - 1] = on if crease >= 0 else _push_out(at, capsules, TOUCH_MARGIN)
                    ids[seat - 1] = crease
                elif len(pts) < MAX_BRIDGES:
                    crease, on = _near_crease(u + s * (v - u), cut, crs)
                    pts.insert(j, on if crease >= 0
                               else _push_out(u + s * (v - u), capsules, TOUCH_MARGIN))
                    ids.insert(j, crease)
                else:
                    continue
                changed = True
                break
        if changed:
            gmax = 1.0
            restructured = True
            continue
        gmax = 0.0
        moved = release = False
        for j in range(1, len(pts) + 1):
            P = pts[j - 1]
            d1, d2 = pcs[j - 1][2], pcs[j][1]
            now = pcs[j - 1][0] + pcs[j][0]
            if ids[j - 1] >= 0:                 # on a crease: along it, or released
                cr = crs[ids[j - 1]]
                slope, c_big, c_small = crease_balance(P, cr, d1, d2)
                gmax = max(gmax, abs(slope))

                def slope_at(Q):
                    return crease_balance(Q, cr, string_piece(Q, nodes[j - 1], capsules)[1],
                                          string_piece(Q, nodes[j + 1], capsules)[1])[0]
                r = cr[5]
                releasing = abs(slope) <= CREASE_SETTLED and max(c_big, c_small) > CREASE_EXIT
                if releasing:
                    release = True
                    tangent, n_big, n_small = crease_frame(P, cr)
                    pull = d1 + d2
                    pull = pull - (pull @ tangent) * tangent
                    if c_big <= 0:
                        pull = pull - (pull @ n_big) * n_big
                    elif c_small <= 0:
                        pull = pull - (pull @ n_small) * n_small
                    if np.linalg.norm(pull) == 0:
                        continue
                    trials = [_push_out(P + alpha * 0.01 * r * pull / np.linalg.norm(pull),
                                        capsules) for alpha in (1.0, 0.1, 0.01, 0.001)]
                else:
                    if abs(slope) <= PATH_TOL:
                        continue
                    curv = (slope_at(crease_turn(P, cr, FD_STEP))
                            - slope_at(crease_turn(P, cr, -FD_STEP))) / (2 * FD_STEP)
                    ds = -slope / curv if curv > 1e-12 / r else -CREASE_STEP * r * np.sign(slope)
                    cap = min(CREASE_CAP * r, 0.5 * min(pcs[j - 1][0], pcs[j][0]))
                    ds = float(np.clip(ds, -cap, cap))
                    trials = [crease_turn(P, cr, alpha * ds) for alpha in (1.0, 0.5, 0.25, 0.125)]
                for trial in trials:    # valid trials only
                    length, ok = valid(trial, j, nodes, skips)
                    if length < now * (1 - 1e-15) and ok:
                        pts[j - 1] = trial
                        if releasing:   # (this point's release, not another's)
                            ids[j - 1] = -1
                        moved = True
                        break
                continue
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
                    # (each straight end: a chord's whole length)
                    s1 = max(pcs[j - 1][0] if pcs[j - 1][3] < 0
                             else float(np.linalg.norm(P - t1)), 1e-6)
                    s2 = max(pcs[j][0] if pcs[j][3] < 0 else float(np.linalg.norm(P - t2)), 1e-6)
                    H = ((np.eye(3) - np.outer(d1, d1)) / s1 + (np.eye(3) - np.outer(d2, d2)) / s2
                         + np.outer(along, along) / min(s1, s2))
                step = -np.linalg.solve(H, g)
                cap = 0.5 * min(pcs[j - 1][0], pcs[j][0])
                if np.linalg.norm(step) > cap:
                    step *= cap / np.linalg.norm(step)
            # a line search: steps 1, 1/2, 1/4, 1/8, then the bridge's middle alone
            along = d2 if np.linalg.norm(t2 - t1) <= 1e-9 else (t2 - t1) / np.linalg.norm(t2 - t1)
            base = P + ((0.5 * (t1 + t2) - P) @ along) * along   # to the bridge's middle, along it
            # (shorter, and neither piece cutting another capsule; failing
            # that, shorter: kernel)
            shorter = None
            this_moved = False
            for alpha in (1.0, 0.5, 0.25, 0.125, 0.0):
                trial = _push_out(base + alpha * step, capsules)
                length, ok = valid(trial, j, nodes, skips)
                if length < now * (1 - 1e-15):
                    if shorter is None:
                        shorter = trial
                    if ok:
                        pts[j - 1] = trial
                        this_moved = True
                        break
            if not this_moved and shorter is not None:
                pts[j - 1] = shorter
                this_moved = True
            moved = moved or this_moved
        if (gmax <= PATH_TOL and not release) or not moved:   # (as short as the length can tell)
            return gmax, changed, total, not moved and not restructured
    crawls = max_iter > 1 and first - total < CRAWL * gmax * total
    return gmax, changed, total, crawls and not restructured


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
        ca, cb, r, *shape = capsules[pc[3]]
        side = stick[1] if pc[3] == stick[0] else 0
        n = max(2, int(np.ceil(pc[0] / spacing)))
        pts += list(bone_wrap_points(p, q, ca, cb, r, np.arange(n) / n, side, *shape))
    pts.append(nodes[-1])
    return np.array(pts)

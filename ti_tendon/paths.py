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

from .physics import bone_surface_point
from .wrapping import bone_axis, bone_cut, bone_wrap, bone_wrap_points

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
    return 1 if np.cross(np.asarray(p) - a, pc[1]) @ axis > 0 else -1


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
            lifts = (c0 < 0 or c1 < 0 or c0 == c1
                     or _arc(pcs[j - 1], nodes[j - 1], nodes[j]) <= LIFT_ARC * capsules[c0][2]
                     or _arc(pcs[j], nodes[j], nodes[j + 1]) <= LIFT_ARC * capsules[c1][2])
            if lifts and cut < 0 and m[0] <= (pcs[j - 1][0] + pcs[j][0]) * (1.0 + 1e-12):
                del pts[j - 1]
                changed = True
                break
        if not changed:   # touch-down (or a bridge point re-seated)
            for j, pc in enumerate(pcs):
                cut, u, v, s = _piece_cut(pc, nodes[j], nodes[j + 1], capsules, skips[j],
                                          skips[j + 1])
                if cut < 0:
                    continue
                seat = _reseat_end(j, len(pts), pcs, cut, u, v, nodes)
                if seat >= 0:
                    pts[seat - 1] = _push_out(_leave(u, v, s, capsules[cut], seat == j + 1),
                                              capsules, TOUCH_MARGIN)
                elif len(pts) < MAX_BRIDGES:
                    pts.insert(j, _push_out(u + s * (v - u), capsules, TOUCH_MARGIN))
                else:
                    continue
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
            now = pcs[j - 1][0] + pcs[j][0]
            along = d2 if np.linalg.norm(t2 - t1) <= 1e-9 else (t2 - t1) / np.linalg.norm(t2 - t1)
            base = P + ((0.5 * (t1 + t2) - P) @ along) * along   # to the bridge's middle, along it
            # (shorter, and neither piece cutting another capsule; failing
            # that, shorter: kernel)
            shorter = None
            for alpha in (1.0, 0.5, 0.25, 0.125, 0.0):
                trial = _push_out(base + alpha * step, capsules)
                back = string_piece(trial, nodes[j - 1], capsules)
                ahead = string_piece(trial, nodes[j + 1], capsules)
                if back[0] + ahead[0] < now * (1 - 1e-15):
                    if shorter is None:
                        shorter = trial
                    if (_piece_cut(back, trial, nodes[j - 1], capsules, set(), skips[j - 1])[0] < 0
                            and _piece_cut(ahead, trial, nodes[j + 1], capsules, set(),
                                           skips[j + 1])[0] < 0):
                        pts[j - 1] = trial
                        moved = True
                        break
            if not moved and shorter is not None:
                pts[j - 1] = shorter
                moved = True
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
        ca, cb, r, *shape = capsules[pc[3]]
        side = stick[1] if pc[3] == stick[0] else 0
        n = max(2, int(np.ceil(pc[0] / spacing)))
        pts += list(bone_wrap_points(p, q, ca, cb, r, np.arange(n) / n, side, *shape))
    pts.append(nodes[-1])
    return np.array(pts)

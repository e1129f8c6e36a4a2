"""The oracle's own capsule geometry (`ti_tendon.oracle`): segment–capsule
gaps, points pushed out of capsules.  Written apart from `ti_tendon.physics`,
whose wrap it checks.  Units: mm."""
from __future__ import annotations

import numpy as np


def _dot(u, v):
    return np.einsum("ij,ij->i", u, v)


def _closest_params(p, q, a, b):
    """Parameters (s, t) ∈ [0, 1]² of the closest points of segments p→q and a→b
    (arrays (K, 3)); a zero-length segment is a point.  Parallel segments take
    s = 0 (any closest pair gives the same distance)."""
    d1, d2, r = q - p, b - a, p - a
    A, E, F = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    B, C = _dot(d1, d2), _dot(d1, r)
    As, Es = np.where(A > 0, A, 1.0), np.where(E > 0, E, 1.0)
    denom = A * E - B * B
    general = denom > 1e-14 * A * E
    s = np.where(general, np.clip((B * F - C * E) / np.where(general, denom, 1.0), 0, 1), 0.0)
    t = (B * s + F) / Es
    outside = (t < 0) | (t > 1)
    t = np.clip(t, 0, 1)
    s = np.where(outside, np.clip((B * t - C) / As, 0, 1), s)
    # a point against a segment, either way round
    s = np.where(E == 0, np.clip(-C / As, 0, 1), s)
    t = np.where(E == 0, 0.0, t)
    t = np.where(A == 0, np.clip(F / Es, 0, 1), t)
    s = np.where(A == 0, 0.0, s)
    return s, t


def segment_capsule_gap(p, q, a, b, radius):
    """Distance (mm) from segment p→q to the capsule around a→b minus its radius,
    the outward unit normal n (from the axis to the segment), and the closest
    parameters (s on p→q, t on a→b): ∂gap/∂p = (1−s) n, ∂/∂q = s n,
    ∂/∂a = −(1−t) n, ∂/∂b = −t n.  All arrays (K, 3) / (K,)."""
    p, q, a, b = (np.atleast_2d(np.asarray(v, float)) for v in (p, q, a, b))
    s, t = _closest_params(p, q, a, b)
    diff = (p + s[:, None] * (q - p)) - (a + t[:, None] * (b - a))
    dist = np.linalg.norm(diff, axis=1)
    n = diff / np.maximum(dist, 1e-300)[:, None]
    return dist - np.asarray(radius, float), n, s, t


def _point_gap(x, cap):
    """Gap (mm) and outward normal of points x (K, 3) against one capsule."""
    a, b, r = cap
    k = len(x)
    g, n, _, _ = segment_capsule_gap(x, x, np.broadcast_to(a, (k, 3)), np.broadcast_to(b, (k, 3)),
                                     np.full(k, r))
    return g, n


def _perpendicular(v):
    """A unit vector perpendicular to v."""
    v = v / max(np.linalg.norm(v), 1e-300)
    w = np.eye(3)[int(np.argmin(np.abs(v)))]
    w = w - (w @ v) * v
    return w / np.linalg.norm(w)


def _push_out(points, movable, caps, margin=0.05, dome=True):
    """Move the movable polyline points out of every capsule (to ``(1 + margin) r``).

    ``dome``: the points of one capsule crossing all move along one direction
    (away from the axis at the crossing's deepest point), so a chord through a
    bone becomes a detour round one side of it; otherwise (a draped start) each
    point moves radially.  Later passes are radial (points already lie near the
    surfaces, their normals consistent)."""
    x = np.array(points, float)
    for sweep in range(12):
        moved = False
        for (a, b, r) in caps:
            a, b = np.asarray(a, float), np.asarray(b, float)
            g, n = _point_gap(x, (a, b, r))
            inside = movable & (g < margin * r * (1 - 1e-9))
            if not inside.any():
                continue
            moved = True
            if dome and sweep == 0:
                # one direction for the whole crossing: from the axis to the
                # chord's closest approach (any normal if it passes through)
                gc, nc, _, _ = segment_capsule_gap(x[0], x[-1], a, b, r)
                u = nc[0]
                if gc[0] + r < 1e-6 * r:
                    chord, axis = x[-1] - x[0], b - a
                    c = np.cross(axis, chord) if np.linalg.norm(axis) > 0 else np.zeros(3)
                    u = c / np.linalg.norm(c) if np.linalg.norm(c) > 1e-12 else _perpendicular(chord)
                for i in np.nonzero(inside)[0]:
                    lo, hi = 0.0, 4.0 * r + abs(g[i])
                    for _ in range(60):   # bisection on the lift along u
                        mid = 0.5 * (lo + hi)
                        if _point_gap(x[i:i + 1] + mid * u, (a, b, r))[0][0] < margin * r:
                            lo = mid
                        else:
                            hi = mid
                    x[i] = x[i] + hi * u
            else:
                x[inside] += ((margin * r - g[inside]) * (1 + 1e-9))[:, None] * n[inside]
        if not moved:
            break
    return x


def outside_capsules(points, capsules):
    """Smallest gap (mm) of points (K, 3) against capsules ``(p0, p1, radius)``:
    negative where a point lies inside one."""
    x = np.atleast_2d(np.asarray(points, float))
    gaps = [_point_gap(x, (np.asarray(a, float), np.asarray(b, float), float(r)))[0]
            for a, b, r in capsules]
    return np.min(gaps, axis=0) if gaps else np.full(len(x), np.inf)

"""The oracle's paths and networks (`ti_tendon.oracle`): `shortest_path` of one
polyline over capsules, `solve_network` of a whole network by minimum
potential energy, each refined and extrapolated in h².  Units: mm, N."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..model import BONE, STRING, Model, law_arrays
from .geometry import (_perpendicular, _point_gap, _push_out, outside_capsules,
                       segment_capsule_gap)
from .interior import _Problem


def _free_map(n_points, free_rows, plane_rows=()):
    """Sparse M (3 N_X, nz): free rows move in x, y, z; plane rows (row, normal)
    in two directions of their plane."""
    rows, cols, vals = [], [], []
    col = 0
    for i in free_rows:
        for a in range(3):
            rows.append(3 * i + a); cols.append(col); vals.append(1.0); col += 1
    for i, normal in plane_rows:
        normal = np.asarray(normal, float) / np.linalg.norm(normal)
        e1 = _perpendicular(normal)
        for e in (e1, np.cross(normal, e1)):
            rows.extend(3 * i + np.arange(3)); cols.extend([col] * 3); vals.extend(e); col += 1
    return sp.csr_matrix((vals, (rows, cols)), shape=(3 * n_points, col))


def _resample(poly, n):
    """n interior points evenly spaced by arc length along a polyline (K, 3),
    ends kept: (n + 2, 3)."""
    poly = np.asarray(poly, float)
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
    if cum[-1] == 0:
        return np.linspace(poly[0], poly[-1], n + 2)
    targets = np.linspace(0, cum[-1], n + 2)
    return np.stack([np.interp(targets, cum, poly[:, a]) for a in range(3)], axis=1)


def _midpoints(poly):
    """The polyline with the midpoint of every piece inserted (h halves)."""
    out = np.empty((2 * len(poly) - 1, 3))
    out[0::2], out[1::2] = poly, 0.5 * (poly[1:] + poly[:-1])
    return out


def _richardson(coarse, fine):
    """Limit of a quantity with an error ∝ h² from levels h and h/2."""
    return fine + (np.asarray(fine) - np.asarray(coarse)) / 3.0


def _end_tangent(poly, on_surface):
    """Unit direction the path leaves poly[0]: the first piece, or (an end on a
    bone, the path curving from it) the one-sided second-order difference."""
    d = poly[1] - poly[0] if not on_surface or len(poly) < 3 else (
        -3 * poly[0] + 4 * poly[1] - poly[2])
    return d / np.linalg.norm(d)


def _piece_pairs(chains, X, caps, held):
    """Constraints (p, q, capsule, radius) of every piece of every chain against
    every capsule (indices into X).  A piece leaving a held point that lies on
    (or in) a bone may start on its surface: its limit there is that point's
    own distance less 1e-6 mm (no limit when the point is on the axis)."""
    pairs = []
    near = {}
    for c, (ia, ib, r) in enumerate(caps):
        for i in np.nonzero(held)[0]:
            d = _point_gap(X[i:i + 1], (X[ia], X[ib], r))[0][0] + r
            if d < r + 1e-6:
                near[(int(i), c)] = d - 1e-6
    for chain in chains:
        for p, q in zip(chain[:-1], chain[1:]):
            for c, (_, _, r) in enumerate(caps):
                rr = min(r, near.get((int(p), c), np.inf), near.get((int(q), c), np.inf))
                if rr > 0:
                    pairs.append((int(p), int(q), c, rr))
    return pairs


def _clear_pieces(X, movable, caps, pairs, margin=0.02):
    """Push the movable ends of pieces that touch or cut a capsule outward
    (along the normal at their closest point) until every piece clears it by
    ``margin`` × its radius: the interior-point start must be strictly feasible."""
    if not pairs:
        return X
    X = X.copy()
    cp, cq, cc, cr = (np.array(v) for v in zip(*pairs))
    cp, cq, cc = cp.astype(int), cq.astype(int), cc.astype(int)
    c0 = np.array([caps[c][0] for c in cc], int)
    c1 = np.array([caps[c][1] for c in cc], int)
    full = np.array([caps[c][2] for c in cc], float)
    for _ in range(500):
        g, n, s, _ = segment_capsule_gap(X[cp], X[cq], X[c0], X[c1], cr)
        # pieces clear by a margin; a contact node only has to be outside
        need = np.where(cp == cq, 1e-9 * full, margin * np.minimum(full, cr) * 0.5)
        # a piece leaving a fixed or contact point near the bone clears it by
        # half that point's own gap (it cannot do better there)
        for e in (cp, cq):
            ge = segment_capsule_gap(X[e], X[e], X[c0], X[c1], cr)[0]
            need = np.where(~movable[e], np.minimum(need, 0.5 * np.maximum(ge, 1e-12)), need)
        bad = np.nonzero(g < need)[0]
        if bad.size == 0:
            return X
        for j in bad:
            push = margin * full[j] - g[j]
            ends = [(cp[j], 1 - s[j]), (cq[j], s[j])]
            ends = [(e, w) for e, w in ends if movable[e]]
            if not ends:
                raise ValueError(f"a piece between two held points cuts a bone (points {cp[j]}, {cq[j]}, capsule {cc[j]}, gap {g[j]:.3g} mm)")
            for e, w in ends:
                X[e] += push * (max(w, 0.3) if len(ends) == 2 else 1.0) * n[j]
    raise ValueError("could not build a start path outside the capsules")


# ------------------------------------------------------------------ shortest path
def shortest_path(a, b, capsules, n_points: int = 15, tol: float = 1e-7, start=None,
                  max_levels: int = 7, min_levels: int = 3):
    """The locally shortest path from point a to point b (mm) outside capsules.

    ``capsules``: list of ``(p0, p1, radius)`` (mm; p0 == p1 is a sphere).  The
    path is a polyline of ``n_points`` interior points kept outside every
    capsule, started from the chord pushed out of the capsules (round one
    side) or from ``start`` (a polyline from a to b, resampled), and refined
    by midpoint insertion (n → 2n + 1) until two successive Richardson limits
    of its length agree to ``tol`` (mm).  Returns a dict: ``length`` (mm, the
    limit), ``length_polyline`` (mm, finest level's L̃), ``error`` (mm, change
    of the limit over the last level), ``tangent_a`` / ``tangent_b`` (unit
    directions the path leaves a and leaves b), ``points`` (finest polyline,
    (n + 2, 3) mm), ``levels`` (list of (n, L̃))."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    caps = [(np.asarray(p0, float), np.asarray(p1, float), float(r)) for p0, p1, r in capsules]
    ends_gap = outside_capsules(np.stack([a, b]), caps)
    if np.any(ends_gap < -1e-9):
        raise ValueError("an end point lies inside a capsule")
    poly = np.linspace(a, b, n_points + 2) if start is None else _resample(start, n_points)
    movable = np.ones(len(poly), bool)
    movable[[0, -1]] = False
    poly = _push_out(poly, movable, caps, dome=start is None)
    levels, limits, err = [], [], np.inf
    for level in range(max_levels):
        if level:
            poly = _midpoints(poly)   # halves of pieces outside the capsules are outside
        poly, length = _shortest_polyline(poly, caps, 1e-4)
        levels.append((len(poly) - 2, length))
        if level:
            limits.append(float(_richardson(levels[-2][1], length)))
        if len(limits) >= 2:
            err = abs(limits[-1] - limits[-2])
            if err <= tol and level + 1 >= min_levels:
                break
    on = ends_gap < 1e-6
    return dict(length=limits[-1] if limits else levels[-1][1], length_polyline=levels[-1][1],
                error=err, tangent_a=_end_tangent(poly, on[0]),
                tangent_b=_end_tangent(poly[::-1], on[1]), points=poly, levels=levels)


def _shortest_polyline(poly, caps, mu0=1e-4):
    """Minimise one polyline's L̃ (ends held) with every piece outside the
    capsules; returns (points, L̃)."""
    K = len(poly)
    X0 = np.vstack([poly] + [np.stack([c0, c1]) for c0, c1, _ in caps])
    cap_rows = [(K + 2 * c, K + 2 * c + 1, r) for c, (_, _, r) in enumerate(caps)]
    held = np.ones(len(X0), bool)
    held[1:K - 1] = False
    chain = np.arange(K)
    pairs = _piece_pairs([chain], X0, cap_rows, held)
    X0 = _clear_pieces(X0, ~held, cap_rows, pairs)
    M = _free_map(len(X0), range(1, K - 1))
    prob = _Problem(X0, M, [chain], {}, cap_rows, pairs, None, 1.0, length_only=True)
    z, _, info = prob.solve(np.zeros(M.shape[1]), tol=1e-9, mu0=mu0)
    if not info["converged"] and not info["residual"] <= 1e-6:   # a round-off floor is fine
        raise RuntimeError(f"shortest path did not converge ({info})")
    X = prob.positions(z)
    return X[:K], float(prob.chains_state(X)[1][0])


# ---------------------------------------------------------------- network solve
def _network_setup(model: Model, loads, start, rest_length):
    """Topology, laws, held/plane/contact nodes and start paths of the named
    elements on the user nodes (string particles, where a model still has
    them, only seed the start paths)."""
    nu = model.n_user_nodes
    x_all = np.array(model.positions if start is None else start, float)
    x = x_all[:nu].copy()
    F = np.array(model.loads if loads is None else loads, float)[:nu]
    rest = np.array(model.named_rest_lengths() if rest_length is None else rest_length, float)
    caps = [(int(i), int(j), float(r)) for (i, j), r in zip(model.bone_nodes, model.bone_radius)]
    held = np.array(model.fixed[:nu], bool)
    for i, j, _ in caps:   # the bones' end nodes are given (the finger's joints are fixed)
        held[[i, j]] = True
    planar = np.any(model.plane_normal[:nu] != 0, axis=1) & ~held
    for i in np.nonzero(planar)[0]:   # start on the plane
        nrm = model.plane_normal[i] / np.linalg.norm(model.plane_normal[i])
        x[i] -= ((x[i] - model.plane_point[i]) @ nrm) * nrm
    contact = np.array(model.contact[:nu], bool) & ~held
    cap_xyz = [(x[i], x[j], r) for i, j, r in caps]
    for i in np.nonzero(contact)[0]:   # a junction starts just outside the bones
        x[i] = _push_out(np.stack([x[i], x[i], x[i]]), np.array([False, True, False]), cap_xyz,
                         margin=1e-3, dome=False)[1]
    elements = []
    for k, e in enumerate(model.elements):
        path = np.asarray(model.paths[k], int)
        ia, ib = int(path[0]), int(path[-1])
        seed = x_all[path] if len(x_all) == model.n_nodes and len(path) > 2 else None
        elements.append(dict(k=k, a=ia, b=ib, string=e.kind == STRING, seed=seed,
                             bone=e.kind == BONE))
    ea = np.array([e.modulus * e.area for e in model.elements])
    law, law_params = law_arrays(model.elements, range(len(model.elements)))
    laws = dict(rest=rest, ea=ea, string=np.array([e.kind == STRING for e in model.elements]),
                law=law, law_params=law_params)
    return x, F, caps, held, planar, contact, elements, laws


def _network_level(model, x, F, caps, held, planar, contact, elements, laws, polys, tol,
                   mu0=1e-4, accept=1e-4):
    """One interior-point solve of the whole network with the given string
    polylines (interior points only): (result dict, polylines)."""
    nu = len(x)
    blocks, chains, offset = [x], [], nu
    for el, poly in zip(elements, polys):
        if el["string"]:
            chains.append(np.r_[el["a"], offset + np.arange(len(poly)), el["b"]])
            blocks.append(poly)
            offset += len(poly)
        else:
            chains.append(np.array([el["a"], el["b"]]))
    X0 = np.vstack(blocks)
    free = [i for i in range(nu) if not held[i] and not planar[i]] + list(range(nu, len(X0)))
    plane_rows = [(i, model.plane_normal[i]) for i in np.nonzero(planar)[0]]
    M = _free_map(len(X0), free, plane_rows)
    pairs = [(int(i), int(i), c, caps[c][2]) for i in np.nonzero(contact)[0]
             for c in range(len(caps))]
    movable = np.ones(len(X0), bool)
    movable[:nu] = False
    strings = [c for c, el in zip(chains, elements) if el["string"]]
    pairs += _piece_pairs(strings, X0, caps, np.r_[held, np.zeros(len(X0) - nu, bool)])
    X0 = _clear_pieces(X0, movable, caps, pairs)
    loads = np.zeros_like(X0)
    loads[:nu] = F
    scale = max(float(np.abs(F).max(initial=0.0)), 1.0)
    lw = dict(laws, eps=1e-9 * scale)
    prob = _Problem(X0, M, chains, lw, caps, pairs, loads, scale)
    z, lam, info = prob.solve(np.zeros(M.shape[1]), tol=tol, mu0=mu0)
    X = prob.positions(z)
    _, L, T, _, _ = prob.chains_state(X)
    support, bone_force = prob.support_forces(X, lam)
    reaction = np.where((held | planar)[:, None], support[:nu], 0.0)
    free_force = np.abs(support[nu:]).max(initial=0.0)
    moving = ~(held | planar)
    free_force = max(free_force, np.abs(support[:nu][moving]).max(initial=0.0))
    for i in np.nonzero(planar)[0]:   # in-plane imbalance of a plane-held node
        nrm = model.plane_normal[i] / np.linalg.norm(model.plane_normal[i])
        free_force = max(free_force, float(np.linalg.norm(support[i] - (support[i] @ nrm) * nrm)))
    contact_force = np.zeros((len(caps), 3))
    contact_force[:len(bone_force)] = bone_force
    def unit(v):
        return v / max(np.linalg.norm(v), 1e-300)
    tangent = np.array([[unit(X[c[1]] - X[c[0]]), unit(X[c[-2]] - X[c[-1]])] for c in chains])
    out = dict(positions=X[:nu].copy(), tension=T.copy(), length=L.copy(), reaction=reaction,
               tangent=tangent,
               contact_force=contact_force, paths=[X[c].copy() for c in chains],
               residual=float(free_force),
               converged=bool(info["converged"] or free_force <= accept * scale),
               iterations=info["iterations"], min_gap=info["min_gap"])
    new_polys = [X[c[1:-1]].copy() if el["string"] else None for el, c in zip(elements, chains)]
    return out, new_polys


def solve_network(model: Model, loads=None, start=None, rest_length=None, n_points: int = 31,
                  levels: int = 2, tol: float = 1e-7, accept: float = 1e-4):
    """Equilibrium of one network with exact strings, by constrained minimum
    potential energy over the free user nodes and every string's path points.

    Π = Σ_strings W(L̃) + Σ_rods,bones W(L) − Σ F·x (W the element energy of
    `ti_tendon.physics`: linear or toe law, tension-only for strings), with
    fixed nodes held at their start positions, plane-held nodes on their
    plane, every free contact node and every path point outside every bone
    capsule (the bones' end nodes are held where they start).  Only *named*
    elements and *user* nodes are unknowns: a string runs from the first to
    the last node of ``model.paths[k]``; particles of a segmented string (if
    the model still has them and ``start`` covers them) only seed its path.

    ``loads`` (n_user or n_nodes, 3) N, default the model's; ``start`` node
    positions (n_user or n_nodes, 3) mm, default the model's; ``rest_length``
    per named element (mm).  Each string gets ``n_points`` interior points,
    doubled (2n + 1) ``levels`` − 1 times; the results of the last two levels
    are extrapolated in h².  Returns a dict (all extrapolated except paths):
    ``positions`` (n_user, 3) mm; ``tension`` (n_elements,) N (strings: the
    one tension of each; rods and bones: axial force); ``length``
    (n_elements,) mm; ``paths`` list per named element of (K, 3) points from
    its first node to its last (finest level); ``tangent`` (n_elements, 2, 3)
    the unit directions each element leaves its first and its last node along
    (finest level: the force on an end node is T times it); ``reaction``
    (n_user, 3) N, the supports' force on the network at fixed (and
    bone-end) nodes and the plane's force at plane-held nodes, bone contact
    shares included by the lever rule (Σ reactions + Σ loads = 0);
    ``contact_force`` (n_bones, 3) N
    on each bone from the strings and nodes pressing on it; ``residual`` N the
    largest unbalanced force of the finest level; ``change`` the largest
    change of a tension between the last two levels (N, an error bound of the
    coarse level); ``converged`` (the last two levels: the interior point met
    ``tol``, or stopped with the largest unbalanced force ≤ ``accept`` × the
    largest load — a kink where a contact switches can stall the last
    digits, far below the discretisation error); ``levels`` (per
    level: n_points, iterations, residual, converged)."""
    x, F, caps, held, planar, contact, elements, laws = _network_setup(model, loads, start,
                                                                       rest_length)
    cap_xyz = [(x[i], x[j], r) for i, j, r in caps]
    polys = []
    for el in elements:
        if not el["string"]:
            polys.append(None)
            continue
        seed = el["seed"]
        line = (np.linspace(x[el["a"]], x[el["b"]], n_points + 2) if seed is None
                else _resample(np.vstack([x[el["a"]], seed[1:-1], x[el["b"]]]), n_points))
        mov = np.ones(len(line), bool)
        mov[[0, -1]] = False
        polys.append(_push_out(line, mov, cap_xyz, dome=seed is None)[1:-1])
    results = []
    for level in range(levels):
        if level:
            x = results[-1]["positions"]
            polys = [None if p is None else _midpoints(np.vstack([x[el["a"]], p, x[el["b"]]]))[1:-1]
                     for el, p in zip(elements, polys)]
        res, polys = _network_level(model, x, F, caps, held, planar, contact, elements, laws,
                                    polys, tol, 1e-4, accept)
        res["n_points"] = len(next((p for p in polys if p is not None), []))
        results.append(res)
    out = dict(results[-1])
    if len(results) >= 2:
        c, f = results[-2], results[-1]
        for key in ("positions", "tension", "length", "reaction", "contact_force"):
            out[key] = _richardson(c[key], f[key])
        out["change"] = float(np.abs(f["tension"] - c["tension"]).max(initial=0.0))
    else:
        out["change"] = np.nan
    # a coarse level may stop short (it only seeds the next): the answer
    # stands on the last two
    out["converged"] = all(r["converged"] for r in results[-2:])
    out["levels"] = [dict(n_points=r["n_points"], iterations=r["iterations"],
                          residual=r["residual"], converged=r["converged"]) for r in results]
    return out

"""A per-network reference solver: SciPy minimisation of the potential energy.

For networks of strings and rods (no bones, no planes) the equilibrium is a
stationary point of Π(x) = Σ_e W_e(L_e) − Σ_i F_i · x_i over the free
coordinates, W_e = ½ (EA/L0)(L − L0)² for taut linear strings and all rods, the
integral of the toe law for toe strings (`ti_tendon.physics`).  This module minimises Π with
SciPy's ``trust-exact`` using the analytic gradient and the dense Hessian
(material + geometric stiffness), one network at a time.  It is the baseline
that ``ti-tendon bench`` compares the batched Taichi solver against and the
tests' oracle: it shares no code with the kernels except the element law of
`ti_tendon.physics` (itself tested against closed forms), and it finds the
equilibrium by a different principle (minimum energy, not force balance).
"""
from __future__ import annotations

import numpy as np

from .model import BONE, Model
from .physics import (capsule_closest_point, element_energy, element_stiffness,
                      element_tension_and_stiffness, tension_only)


def energy_parts(model: Model, x: np.ndarray, rest, ea, loads):
    """Π, ∇Π (N, 3) and the dense Hessian (3N, 3N) at positions x (N, 3)."""
    ends = model.ends
    is_string = tension_only(model.kind)
    d = x[ends[:, 1]] - x[ends[:, 0]]
    length = np.linalg.norm(d, axis=1)
    n = d / length[:, None]
    law = dict(toe_strain=model.toe_strain, toe_shape=model.toe_shape)
    t, dt = element_tension_and_stiffness(length, rest, ea, is_string, **law)
    energy = np.sum(element_energy(length, rest, ea, is_string, **law)) - np.sum(loads * x)
    grad = -loads.copy()
    np.add.at(grad, ends[:, 1], t[:, None] * n)
    np.add.at(grad, ends[:, 0], -t[:, None] * n)
    # the exact Hessian: nothing from a slack string, the full geometric term
    kel = element_stiffness(n, length, t, dt, is_slack=is_string & (t <= 0.0))
    N = x.shape[0]
    H = np.zeros((N, 3, N, 3))
    for (a, b), blk in zip(ends, kel):
        H[a, :, a, :] += blk
        H[b, :, b, :] += blk
        H[a, :, b, :] -= blk
        H[b, :, a, :] -= blk
    return energy, grad, H.reshape(3 * N, 3 * N)


def solve_reference(model: Model, rest_length=None, loads=None, start=None,
                    tol: float = 1e-6, max_iter: int = 2000):
    """Equilibrium positions (N, 3) of one network by energy minimisation.

    ``rest_length`` is per named element (defaults to the model's), ``loads``
    (N, 3).  Returns ``(positions, converged, residual)`` with the residual
    the largest unbalanced nodal force (N), converged when it is at most
    ``tol`` × the largest load.
    """
    from scipy.optimize import minimize

    if any(e.kind == BONE for e in model.elements) or np.any(model.plane_normal != 0):
        raise ValueError("the reference solver handles strings and rods only")
    named = model.named_rest_lengths() if rest_length is None else np.asarray(rest_length)
    rest = model.internal_rest_lengths(named)
    ea = model.stiffness
    loads = model.loads if loads is None else np.asarray(loads, float)
    x0 = (model.positions if start is None else np.asarray(start, float)).copy()
    free = ~model.fixed
    # Planar networks stay planar: only the coordinates that can move are free.
    dims = [0, 1] if np.all(x0[:, 2] == 0) and np.all(loads[:, 2] == 0) else [0, 1, 2]
    mask = np.zeros_like(x0, bool)
    mask[np.ix_(free, dims)] = True
    flat = mask.reshape(-1)

    def unpack(u):
        x = x0.copy().reshape(-1)
        x[flat] = u
        return x.reshape(-1, 3)

    def fun(u):
        e, g, _ = energy_parts(model, unpack(u), rest, ea, loads)
        return e, g.reshape(-1)[flat]

    def hess(u):
        _, _, H = energy_parts(model, unpack(u), rest, ea, loads)
        H = H[np.ix_(flat, flat)]
        return H + 1e-9 * np.trace(H) / max(len(H), 1) * np.eye(len(H))

    peak = np.linalg.norm(loads, axis=1).max()
    target = tol * peak if peak > 0 else 1e-9
    res = minimize(fun, x0.reshape(-1)[flat], jac=True, hess=hess, method="trust-exact",
                   options={"gtol": target, "maxiter": max_iter})
    x = unpack(res.x)
    _, g, _ = energy_parts(model, x, rest, ea, loads)
    residual = float(np.abs(g.reshape(-1)[flat]).max(initial=0.0))
    return x, residual <= target * 1.0000001, residual


def solve_reference_contact(model: Model, rest_length=None, loads=None, start=None,
                            tol: float = 1e-9, max_iter: int = 500, bone_radius=None):
    """Equilibrium of one network *with bones* by constrained energy minimisation.

    Π(x) (as `energy_parts`, bones included as stiff rods) is minimised by
    SciPy's SLSQP over the free coordinates with one inequality per contact
    node and capsule, ``|x_i − axis_c| − r_c ≥ 0`` (analytic gradients: the
    normal n at the node, −(1 − t) n and −t n at the bone's ends, the lever
    rule), and one equality per plane-held node; then polished on the KKT
    conditions of the constraints SLSQP left active (``scipy.optimize.root``).
    It shares only the element law and the energy with the solver, and finds
    the equilibrium by a different principle (a constrained minimum).

    ``rest_length`` per named element, ``loads`` (N, 3), ``start`` (N, 3),
    ``bone_radius`` (n_bones,) mm (default the model's: one network of a batch
    whose radii differ, e.g. `Result.radii(b)`).
    Returns a dict: ``positions`` (N, 3) mm; ``contact`` {(node, bone):
    force (3,) N the bone exerts on the node} for active contacts;
    ``reaction`` (N, 3) N at fixed nodes (the supports' force on the network,
    bone contact shares included); ``residual`` (N) the largest KKT residual;
    ``converged``.  Segmented strings are chains of segments, as in the model.
    """
    from scipy.optimize import minimize, root

    named = model.named_rest_lengths() if rest_length is None else np.asarray(rest_length)
    rest = model.internal_rest_lengths(named)
    ea = model.stiffness
    loads = model.loads if loads is None else np.asarray(loads, float)
    x0 = (model.positions if start is None else np.asarray(start, float)).copy()
    free = np.nonzero(~model.fixed)[0]
    flat = (free[:, None] * 3 + np.arange(3)).reshape(-1)
    bones = model.bone_nodes
    radius = model.bone_radius if bone_radius is None else np.asarray(bone_radius, float)
    pairs = [(int(i), c) for i in np.nonzero(model.contact)[0] for c in range(len(radius))]
    planes = [int(i) for i in np.nonzero(np.any(model.plane_normal != 0, axis=1))[0]]

    def unpack(u):
        x = x0.reshape(-1).copy()
        x[flat] = u
        return x.reshape(-1, 3)

    def gap(x, i, c):
        q, t = capsule_closest_point(x[i], x[bones[c, 0]], x[bones[c, 1]])
        d = x[i] - q
        dist = float(np.linalg.norm(d))
        return dist - radius[c], d / max(dist, 1e-300), float(t)

    def gaps(u):
        x = unpack(u)
        return np.array([gap(x, i, c)[0] for i, c in pairs])

    def gaps_jac(u):
        x = unpack(u)
        J = np.zeros((len(pairs), x.size))
        for row, (i, c) in enumerate(pairs):
            _, n, t = gap(x, i, c)
            J[row, 3 * i:3 * i + 3] += n
            J[row, 3 * bones[c, 0]:3 * bones[c, 0] + 3] -= (1 - t) * n
            J[row, 3 * bones[c, 1]:3 * bones[c, 1] + 3] -= t * n
        return J[:, flat]

    def planes_res(u):
        x = unpack(u)
        return np.array([(x[i] - model.plane_point[i]) @ model.plane_normal[i] for i in planes])

    def planes_jac(u):
        J = np.zeros((len(planes), x0.size))
        for row, i in enumerate(planes):
            J[row, 3 * i:3 * i + 3] = model.plane_normal[i]
        return J[:, flat]

    def fun(u):
        e, g, _ = energy_parts(model, unpack(u), rest, ea, loads)
        return e, g.reshape(-1)[flat]

    cons = []
    if pairs:
        cons.append(dict(type="ineq", fun=gaps, jac=gaps_jac))
    if planes:
        cons.append(dict(type="eq", fun=planes_res, jac=planes_jac))
    res = minimize(fun, x0.reshape(-1)[flat], jac=True, method="SLSQP", constraints=cons,
                   options=dict(ftol=1e-16, maxiter=max_iter))
    u = res.x
    scale = max(float(np.linalg.norm(loads, axis=1).max()), 1e-12)
    active = [k for k, g in enumerate(gaps(u)) if g < 1e-5] if pairs else []

    def kkt(z):
        """∇Π = Jᵀλ (active contacts) + Jᵀμ (planes), and every active gap = 0."""
        uu, lam, mu = z[:u.size], z[u.size:u.size + len(active)], z[u.size + len(active):]
        _, g = fun(uu)
        r = g.copy()
        if active:
            r -= gaps_jac(uu)[active].T @ lam
        if planes:
            r -= planes_jac(uu).T @ mu
        out = [r / scale]
        if active:
            out.append(gaps(uu)[active])
        if planes:
            out.append(planes_res(uu))
        return np.concatenate(out)

    # multipliers from least squares at the SLSQP point, then Newton on the KKT system
    _, g = fun(u)
    A = np.vstack(([gaps_jac(u)[active]] if active else [np.zeros((0, u.size))])
                  + ([planes_jac(u)] if planes else []))
    mult = np.linalg.lstsq(A.T, g, rcond=None)[0] if A.size else np.zeros(0)
    z0 = np.concatenate([u, mult])
    sol = root(kkt, z0, method="hybr", options=dict(xtol=1e-15))
    z = sol.x if np.abs(kkt(sol.x)).max() <= np.abs(kkt(z0)).max() else z0
    u, lam = z[:u.size], z[u.size:u.size + len(active)]
    x = unpack(u)
    contact = {}
    node_force = -energy_parts(model, x, rest, ea, loads)[1]   # elements + loads on each node
    for k, lk in zip(active, lam):
        i, c = pairs[k]
        _, n, t = gap(x, i, c)
        contact[(i, c)] = lk * n
        node_force[bones[c, 0]] -= (1 - t) * lk * n
        node_force[bones[c, 1]] -= t * lk * n
    reaction = np.where(model.fixed[:, None], -node_force, 0.0)
    residual = float(np.abs(kkt(z)[:u.size]).max() * scale)
    ok = residual <= tol * scale and (not pairs or gaps(u).min() >= -1e-9) and all(
        lk >= -1e-9 * scale for lk in lam)
    return dict(positions=x, contact=contact, reaction=reaction, residual=residual,
                converged=bool(ok))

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
from .physics import bone_closest_point, element_law, element_stiffness, tension_only


def energy_parts(model: Model, x: np.ndarray, rest, ea, loads):
    """Π, ∇Π (N, 3) and the dense Hessian (3N, 3N) at positions x (N, 3)."""
    ends = model.ends
    is_string = tension_only(model.kind)
    d = x[ends[:, 1]] - x[ends[:, 0]]
    length = np.linalg.norm(d, axis=1)
    n = d / length[:, None]
    t, dt, w = element_law(length, rest, ea, is_string, model.law, model.law_params)
    energy = np.sum(w) - np.sum(loads * x)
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
    from scipy.optimize import minimize

    named = model.named_rest_lengths() if rest_length is None else np.asarray(rest_length)
    loads = model.loads if loads is None else np.asarray(loads, float)
    x0 = (model.positions if start is None else np.asarray(start, float)).copy()
    radius = model.bone_radius if bone_radius is None else np.asarray(bone_radius, float)
    pb = _ContactProblem(model, model.internal_rest_lengths(named), loads, x0, radius)
    cons = []
    if pb.pairs:
        cons.append(dict(type="ineq", fun=pb.gaps, jac=pb.gaps_jac))
    if pb.planes:
        cons.append(dict(type="eq", fun=pb.planes_res, jac=pb.planes_jac))
    res = minimize(pb.fun, x0.reshape(-1)[pb.flat], jac=True, method="SLSQP", constraints=cons,
                   options=dict(ftol=1e-16, maxiter=max_iter))
    scale = max(float(np.linalg.norm(loads, axis=1).max()), 1e-12)
    active = [k for k, g in enumerate(pb.gaps(res.x)) if g < 1e-5] if pb.pairs else []
    z = _kkt_polish(pb, res.x, active, scale)
    u, lam = z[:res.x.size], z[res.x.size:res.x.size + len(active)]
    x = pb.unpack(u)
    contact = {}
    node_force = -energy_parts(model, x, pb.rest, pb.ea, loads)[1]   # elements + loads
    bones = model.bone_nodes
    for k, lk in zip(active, lam):
        i, c = pb.pairs[k]
        _, n, t = pb.gap(x, i, c)
        contact[(i, c)] = lk * n
        node_force[bones[c, 0]] -= (1 - t) * lk * n
        node_force[bones[c, 1]] -= t * lk * n
    reaction = np.where(model.fixed[:, None], -node_force, 0.0)
    residual = float(np.abs(pb.kkt(z, active, scale)[:u.size]).max() * scale)
    ok = residual <= tol * scale and (not pb.pairs or pb.gaps(u).min() >= -1e-9) and all(
        lk >= -1e-9 * scale for lk in lam)
    return dict(positions=x, contact=contact, reaction=reaction, residual=residual,
                converged=bool(ok))


class _ContactProblem:
    """The constrained minimum of `solve_reference_contact`: Π over the free
    coordinates, one gap |x_i − axis_c| − r_c per contact node and capsule
    (`ti_tendon.physics.capsule_closest_point`), one plane residual per
    plane-held node, and their Jacobians."""

    def __init__(self, model: Model, rest, loads, x0, radius):
        self.model, self.rest, self.ea, self.loads, self.x0 = (model, rest, model.stiffness,
                                                               loads, x0)
        self.radius = radius
        free = np.nonzero(~model.fixed)[0]
        self.flat = (free[:, None] * 3 + np.arange(3)).reshape(-1)
        self.pairs = [(int(i), c) for i in np.nonzero(model.contact)[0]
                      for c in range(len(radius))]
        self.planes = [int(i) for i in np.nonzero(np.any(model.plane_normal != 0, axis=1))[0]]

    def unpack(self, u):
        x = self.x0.reshape(-1).copy()
        x[self.flat] = u
        return x.reshape(-1, 3)

    def gap(self, x, i, c):
        """(gap mm, outward unit normal, axis parameter t) of node i and bone c."""
        a, b = self.model.bone_nodes[c]
        q, t = bone_closest_point(x[i], x[a], x[b], self.model.bone_kind[c])
        d = x[i] - q
        dist = float(np.linalg.norm(d))
        return dist - self.radius[c], d / max(dist, 1e-300), float(t)

    def gaps(self, u):
        x = self.unpack(u)
        return np.array([self.gap(x, i, c)[0] for i, c in self.pairs])

    def gaps_jac(self, u):
        x = self.unpack(u)
        bones = self.model.bone_nodes
        J = np.zeros((len(self.pairs), x.size))
        for row, (i, c) in enumerate(self.pairs):
            _, n, t = self.gap(x, i, c)
            J[row, 3 * i:3 * i + 3] += n
            J[row, 3 * bones[c, 0]:3 * bones[c, 0] + 3] -= (1 - t) * n
            J[row, 3 * bones[c, 1]:3 * bones[c, 1] + 3] -= t * n
        return J[:, self.flat]

    def planes_res(self, u):
        x, m = self.unpack(u), self.model
        return np.array([(x[i] - m.plane_point[i]) @ m.plane_normal[i] for i in self.planes])

    def planes_jac(self, u):
        J = np.zeros((len(self.planes), self.x0.size))
        for row, i in enumerate(self.planes):
            J[row, 3 * i:3 * i + 3] = self.model.plane_normal[i]
        return J[:, self.flat]

    def fun(self, u):
        e, g, _ = energy_parts(self.model, self.unpack(u), self.rest, self.ea, self.loads)
        return e, g.reshape(-1)[self.flat]

    def kkt(self, z, active, scale):
        """∇Π = Jᵀλ (active contacts) + Jᵀμ (planes), and every active gap = 0."""
        n = self.flat.size
        uu, lam, mu = z[:n], z[n:n + len(active)], z[n + len(active):]
        _, g = self.fun(uu)
        r = g.copy()
        if active:
            r -= self.gaps_jac(uu)[active].T @ lam
        if self.planes:
            r -= self.planes_jac(uu).T @ mu
        out = [r / scale]
        if active:
            out.append(self.gaps(uu)[active])
        if self.planes:
            out.append(self.planes_res(uu))
        return np.concatenate(out)


def _kkt_polish(pb: _ContactProblem, u, active, scale):
    """Multipliers by least squares at the SLSQP point u, then Newton on the KKT
    system (``scipy.optimize.root``); the better of the two: z = (u, λ, μ)."""
    from scipy.optimize import root

    _, g = pb.fun(u)
    A = np.vstack(([pb.gaps_jac(u)[active]] if active else [np.zeros((0, u.size))])
                  + ([pb.planes_jac(u)] if pb.planes else []))
    mult = np.linalg.lstsq(A.T, g, rcond=None)[0] if A.size else np.zeros(0)
    z0 = np.concatenate([u, mult])
    sol = root(lambda z: pb.kkt(z, active, scale), z0, method="hybr", options=dict(xtol=1e-15))
    better = np.abs(pb.kkt(sol.x, active, scale)).max() <= np.abs(pb.kkt(z0, active, scale)).max()
    return sol.x if better else z0

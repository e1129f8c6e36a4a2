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
from .physics import (element_energy, element_stiffness, element_tension_and_stiffness,
                      tension_only)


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

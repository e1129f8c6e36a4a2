"""An independent oracle: SciPy minimisation of the total potential energy.

    Π(x) = Σ_e ½ (E·A/L0)_e (L_e − L0_e)²₊  −  Σ_i F_i · x_i

over the free coordinates (fixed nodes held), with its analytic gradient and
Hessian, minimised by ``scipy.optimize.minimize(method="trust-exact")`` and
polished on ∇Π = 0 by ``scipy.optimize.root``.  The
networks are pre-tensioned so that the minimum is unique (checked: the Hessian
at the minimum is positive definite).  A planar network is solved by ti-tendon
in 3-D (z free) and must stay in its plane.  Positions, tensions and reactions
agree with the oracle to 1e-6 relative.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize, root

import ti_tendon as tt
from ti_tendon.model import STRING

RTOL = 1e-6
MAX_ITER = 20_000   # converging cases here take < 300 sweeps; keeps failures cheap

def energy_oracle(model):
    """Equilibrium of ``model`` by energy minimisation: positions (N, 3),
    internal tensions (E,), reactions (N, 3), Hessian at the minimum, |∇Π|∞."""
    free = np.nonzero(~model.fixed)[0]
    x0 = model.positions.copy()
    ends, L0 = model.ends, model.rest_length
    k = model.stiffness / L0
    one_sided = model.kind == STRING
    F = model.loads

    def geometry(z):
        x = x0.copy()
        x[free] = z.reshape(-1, 3)
        d = x[ends[:, 1]] - x[ends[:, 0]]
        L = np.linalg.norm(d, axis=1)
        s = L - L0
        s = np.where(one_sided, np.maximum(s, 0.0), s)
        return x, d, L, s

    def energy(z):
        _, _, _, s = geometry(z)
        return 0.5 * np.sum(k * s * s) - np.sum(F[free] * z.reshape(-1, 3))

    def nodal_force(z):
        """Force of the elements and loads on every node, (N, 3)."""
        x, d, L, s = geometry(z)
        fe = (k * s / L)[:, None] * d          # pull on end 0 towards end 1
        f = F.copy()
        np.add.at(f, ends[:, 0], fe)
        np.add.at(f, ends[:, 1], -fe)
        return f

    def grad(z):
        return -nodal_force(z)[free].reshape(-1)

    def hess(z):
        x, d, L, s = geometry(z)
        n = d / L[:, None]
        t = k * s
        kmat = np.where(one_sided & (s <= 0.0), 0.0, k)
        kgeo = t / L
        H = np.zeros((x.shape[0], 3, x.shape[0], 3))
        for e, (a, c) in enumerate(ends):
            nn = np.outer(n[e], n[e])
            Ke = kmat[e] * nn + kgeo[e] * (np.eye(3) - nn)
            H[a, :, a] += Ke
            H[c, :, c] += Ke
            H[a, :, c] -= Ke
            H[c, :, a] -= Ke
        return H[free][:, :, free].reshape(3 * free.size, 3 * free.size)

    res = minimize(energy, x0[free].reshape(-1), jac=grad, hess=hess, method="trust-exact",
                   options=dict(gtol=1e-10, maxiter=2000))
    # Energy values stop resolving progress near |∇Π| ~ 1e-7 N (round-off in Π);
    # finish on the stationarity condition ∇Π = 0 itself, from inside the basin.
    polish = root(grad, res.x, jac=hess, method="hybr", options=dict(xtol=1e-15))
    z = polish.x if np.abs(grad(polish.x)).max() < np.abs(grad(res.x)).max() else res.x
    x, _, _, s = geometry(z)
    reaction = -nodal_force(z)
    reaction[free] = 0.0
    return x, k * s, reaction, hess(z), float(np.abs(grad(z)).max())

def rel_err(got, want):
    return float(np.abs(np.asarray(got) - want).max() / np.abs(want).max())

def check_against_oracle(model, method="accelerated"):
    x, t, reaction, H, gmax = energy_oracle(model)
    peak = np.linalg.norm(model.loads, axis=1).max()
    # the oracle itself: a genuine, unique minimum
    assert gmax <= 1e-9 * peak, f"oracle did not converge: |grad| = {gmax}"
    eig = np.linalg.eigvalsh(H)
    assert eig[0] > 1e-6 * eig[-1], "equilibrium not unique (singular Hessian)"
    r = tt.solve(model, method=method, max_iter=MAX_ITER)
    assert bool(r.converged[0]), r.to_dict()["diagnostics"]
    assert r.residual[0] <= r.tolerance[0] == pytest.approx(1e-6 * peak)
    assert rel_err(r.positions[0], x) <= RTOL
    assert rel_err(r.tension_internal[0], t) <= RTOL
    assert rel_err(r.reaction[0], reaction) <= RTOL
    # tension-only: what the oracle finds slack, the solver finds slack (and vice versa)
    slack = t <= 1e-9 * np.abs(t).max()
    assert np.all(r.tension_internal[0][slack] == 0.0)
    return r

CYCLE = ("BUG: the relaxation falls into a limit cycle (one or more strings toggling "
         "slack ↔ taut, the residual repeating every 4–6 sweeps) on this "
         "well-posed network (positive-definite Hessian at the energy minimum) and "
         "stops at max_iter unconverged")
# (dim, seed, method) that currently cycle; remove an entry when it passes
KNOWN_CYCLES: set = set()

def cases():
    for dim in (2, 3):
        for seed in range(6):
            for method in ("accelerated", "jacobi", "newton"):
                marks = ([pytest.mark.xfail(strict=True, reason=CYCLE)]
                         if (dim, seed, method) in KNOWN_CYCLES else [])
                yield pytest.param(dim, seed, method, marks=marks,
                                   id=f"{dim}d-seed{seed}-{method}")

@pytest.mark.parametrize("dim, seed, method", list(cases()))
def test_random_network_matches_energy_minimum(make_random_network, dim, seed, method):
    model = make_random_network(seed, dim=dim)
    r = check_against_oracle(model, method=method)
    if dim == 2:
        # solved in 3-D with z free: a planar network stays in its plane
        assert np.all(r.positions[0][:, 2] == 0.0)
        assert np.all(r.reaction[0][:, 2] == 0.0)

@pytest.mark.parametrize("method", ["accelerated", "newton"])
def test_larger_3d_network_matches_energy_minimum(make_random_network, method):
    check_against_oracle(make_random_network(11, dim=3, n_free=12, n_anchor=10, n_links=16),
                         method=method)

@pytest.mark.parametrize("method", ["accelerated", "jacobi", "newton"])
def test_two_node_network_with_stiff_link(make_random_network, method):
    """The smallest cycling network found: two free nodes joined by a short, stiff
    string (k ≈ 157 N/mm vs ≈ 20 N/mm to the anchors)."""
    model = make_random_network(1, dim=2, n_free=2, n_anchor=4, n_links=1)
    check_against_oracle(model, method=method)

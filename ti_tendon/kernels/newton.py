"""Taichi kernel of Newton's method per network (strings and rods, no bones or planes).

One thread per network.  The unknowns are the free nodes' coordinates
(``dim`` = 2 for planar networks, 3 otherwise), numbered so that the reduced
stiffness is banded (half-bandwidth ``bw``, stored as rows of ``bw + 1``
numbers in a per-network scratch array).  Each iteration:

1. the stiffness  K = Σ_e k' n nᵀ + T/L (I − n nᵀ)  is assembled (the element
   stiffness of `ti_tendon.physics`, exact geometric term), with slack strings
   kept at ``ε k n nᵀ`` — the slack-stiffness continuation: ε = 0.1 · 0.3^k down
   to 1e-6 (from a warm start 1e-3 · 0.3^k: `EPS_WARM`).  (Keeping slack
   strings at full k, the relaxation's safeguard, stopped Newton converging on
   99.95 % of GA lattices in the prototype; the continuation converged on all
   of them in 15–21 iterations.)
2. a banded Cholesky factor solves K p = f, with f the unbalanced force;
3. a backtracking line search on the total potential energy
   Π = Σ ½ k (L − L0)² − Σ F·x (convex for tension-only strings) accepts the
   first α ∈ {1, ½, ¼, …} with Armijo's decrease, or — once Π cannot resolve
   the decrease in floating point — with a smaller unbalanced force.

Convergence is the relaxation's test: every free node's unbalanced force ≤
``tol[b]``.  A non-positive pivot (a rod in compression makes Π non-convex; a
mechanism makes K singular) or a failed line search stops the network with
status `FALLBACK`; the driver hands it to the relaxation.
"""
import taichi as ti

from .physics import (element_energy, element_stiffness, element_tension,
                      element_tension_and_stiffness, law_params_at, unpack_sym3)

RUNNING, CONVERGED, FALLBACK, NOT_CONVERGED = 0, 1, 2, 3
EPS_START, EPS_FACTOR, EPS_MIN = 0.1, 0.3, 1e-6
# From a warm start (a nearby equilibrium: solve's ``state``, e.g. a child's
# parent) the slack set is nearly right and the continuation only slows Newton.
# Measured on 47,373 children of an estimation–exploration run, iterations a
# network: from their parents 4.37 (ε from 0.1), 2.90 (1e-3), 3.01 (1e-6); the
# same networks from their drawing 10.75 (0.1), 12.98 (1e-3).  (ε scaled by the
# start's residual over the load: 3.6–4.0 warm — a child's start is 50–100 %
# out of balance.  "Any string taut" cannot tell them apart: a lattice drawn at
# its spans has taut strings.)
EPS_WARM = 1e-3
ARMIJO = 1e-4
MAX_HALVINGS = 40


@ti.func
def _position(x: ti.template(), b, i):
    return ti.Vector([x[b, i, 0], x[b, i, 1], x[b, i, 2]])


@ti.func
def _law(length, rest, k, is_string, law: ti.template(), law_params: ti.template(), e,
         nonlinear_law: ti.template()):
    """(T, dT/dL) of element e: the linear law, or each string's own (toe) law."""
    t = 0.0
    dt = k
    if ti.static(nonlinear_law):
        t, dt = element_tension_and_stiffness(length, rest, k, is_string, law[e],
                                              law_params_at(law_params, e))
    else:
        t = element_tension(length, rest, k, is_string)
    return t, dt


@ti.func
def evaluate(x: ti.template(), load: ti.template(), rest: ti.template(),
             k_axial: ti.template(), is_string: ti.template(), law: ti.template(),
             law_params: ti.template(), ends: ti.template(),
             dof: ti.template(), tension: ti.template(), force: ti.template(),
             g: ti.template(), b, dim: ti.template(), nonlinear_law: ti.template()):
    """Tensions, the gathered force at every node (load + elements), the free
    DOFs' unbalanced force ``g``; returns (Π, largest free-node |force|)."""
    n_nodes = x.shape[1]
    energy = 0.0
    for i in range(n_nodes):
        for c in ti.static(range(3)):
            force[b, i, c] = load[b, i, c]
            energy -= load[b, i, c] * x[b, i, c]
    for e in range(ends.shape[0]):
        ia = ends[e, 0]
        ib = ends[e, 1]
        d = _position(x, b, ib) - _position(x, b, ia)
        length = d.norm()
        n = d / ti.max(length, 1e-30)
        t, _ = _law(length, rest[b, e], k_axial[b, e], is_string[e] != 0, law,
                    law_params, e, nonlinear_law)
        energy += element_energy(length, rest[b, e], k_axial[b, e], is_string[e] != 0,
                                 law[e], law_params_at(law_params, e))
        tension[b, e] = t
        for c in ti.static(range(3)):   # one thread per network: plain (non-atomic) sums
            force[b, ia, c] = force[b, ia, c] + t * n[c]
            force[b, ib, c] = force[b, ib, c] - t * n[c]
    res = 0.0
    for i in range(n_nodes):
        if dof[i] >= 0:
            f2 = 0.0
            for c in ti.static(range(dim)):
                g[b, dof[i] + c] = force[b, i, c]
                f2 += force[b, i, c] * force[b, i, c]
            res = ti.max(res, f2)
    return energy, ti.sqrt(res)


@ti.func
def _band_add(H: ti.template(), b, row, col, value, bw):
    """Add to the lower band: H[b, row, bw + col − row] holds K[row, col], col ≤ row."""
    H[b, row, bw + col - row] = H[b, row, bw + col - row] + value


@ti.func
def assemble(x: ti.template(), rest: ti.template(), k_axial: ti.template(),
             is_string: ti.template(), law: ti.template(), law_params: ti.template(),
             ends: ti.template(), dof: ti.template(), H: ti.template(), b, n_dof, bw,
             slack_scale, dim: ti.template(), nonlinear_law: ti.template()):
    """The reduced stiffness of network b (lower band), slack strings at slack_scale·k."""
    for r in range(n_dof):
        for c in range(bw + 1):
            H[b, r, c] = 0.0
    for e in range(ends.shape[0]):
        ia = ends[e, 0]
        ib = ends[e, 1]
        da = dof[ia]
        db = dof[ib]
        if da >= 0 or db >= 0:
            d = _position(x, b, ib) - _position(x, b, ia)
            length = ti.max(d.norm(), 1e-30)
            n = d / length
            t, dt = _law(length, rest[b, e], k_axial[b, e], is_string[e] != 0, law,
                         law_params, e, nonlinear_law)
            slack = is_string[e] != 0 and t <= 0.0
            K = unpack_sym3(element_stiffness(n, length, t, dt, slack, slack_scale, False))
            for p in ti.static(range(dim)):
                for q in ti.static(range(dim)):
                    if p >= q:   # diagonal blocks: lower triangle only
                        if da >= 0:
                            _band_add(H, b, da + p, da + q, K[p, q], bw)
                        if db >= 0:
                            _band_add(H, b, db + p, db + q, K[p, q], bw)
                    if da >= 0 and db >= 0:   # the coupling block, in the lower triangle
                        hi = ti.max(da, db)
                        lo = ti.min(da, db)
                        _band_add(H, b, hi + p, lo + q, -K[p, q], bw)


@ti.func
def cholesky_solve(H: ti.template(), g: ti.template(), step: ti.template(), b, n_dof, bw):
    """Factor the band in place (H = L Lᵀ) and solve K step = g; False on a
    non-positive pivot (K not positive definite)."""
    ok = True
    for j in range(n_dof):
        if ok:
            s = H[b, j, bw]
            for k in range(ti.max(0, j - bw), j):
                s -= H[b, j, bw + k - j] * H[b, j, bw + k - j]
            if s <= 0.0:
                ok = False
            else:
                ljj = ti.sqrt(s)
                H[b, j, bw] = ljj
                for i in range(j + 1, ti.min(n_dof, j + bw + 1)):
                    s2 = H[b, i, bw + j - i]
                    for k in range(ti.max(0, i - bw), j):
                        s2 -= H[b, i, bw + k - i] * H[b, j, bw + k - j]
                    H[b, i, bw + j - i] = s2 / ljj
    if ok:
        for i in range(n_dof):          # L y = g
            s = g[b, i]
            for k in range(ti.max(0, i - bw), i):
                s -= H[b, i, bw + k - i] * step[b, k]
            step[b, i] = s / H[b, i, bw]
        for ii in range(n_dof):         # Lᵀ step = y
            i = n_dof - 1 - ii
            s = step[b, i]
            for k in range(i + 1, ti.min(n_dof, i + bw + 1)):
                s -= H[b, k, bw + i - k] * step[b, k]
            step[b, i] = s / H[b, i, bw]
    return ok


@ti.kernel
def newton(x: ti.types.ndarray(), x0: ti.types.ndarray(), load: ti.types.ndarray(),
           rest: ti.types.ndarray(), k_axial: ti.types.ndarray(),
           is_string: ti.types.ndarray(), law: ti.types.ndarray(),
           law_params: ti.types.ndarray(), ends: ti.types.ndarray(), dof: ti.types.ndarray(),
           tol: ti.types.ndarray(), iters: ti.types.ndarray(), residual: ti.types.ndarray(),
           status: ti.types.ndarray(), tension: ti.types.ndarray(),
           force: ti.types.ndarray(), H: ti.types.ndarray(), g: ti.types.ndarray(),
           step: ti.types.ndarray(), max_iter: ti.i32, n_dof: ti.i32, bw: ti.i32,
           slack_start: float,
           dim: ti.template(), nonlinear_law: ti.template(), grain: ti.template()):
    """Newton iterations for every network b with status[b] == RUNNING
    (``grain``: loop slots per network, see kernels/relax.py); the slack
    continuation starts at ``slack_start`` (EPS_START cold, EPS_WARM warm)."""
    n_net = x.shape[0]
    n_nodes = x.shape[1]
    for slot in range(n_net * grain):
        b = slot // grain
        if slot % grain == 0 and status[b] == RUNNING:
            energy, res = evaluate(x, load, rest, k_axial, is_string, law, law_params,
                                   ends, dof, tension, force, g, b, dim, nonlinear_law)
            slack_scale = slack_start
            n_iter = 0
            for it in range(max_iter + 1):
                if res <= tol[b]:
                    status[b] = CONVERGED
                    break
                if it == max_iter:
                    status[b] = NOT_CONVERGED
                    break
                assemble(x, rest, k_axial, is_string, law, law_params, ends, dof, H, b,
                         n_dof, bw, slack_scale, dim, nonlinear_law)
                if not cholesky_solve(H, g, step, b, n_dof, bw):
                    status[b] = FALLBACK
                    break
                slope = 0.0   # f·p > 0: p descends Π
                for r in range(n_dof):
                    slope += g[b, r] * step[b, r]
                for i in range(n_nodes):
                    for c in ti.static(range(3)):
                        x0[b, i, c] = x[b, i, c]
                alpha = 1.0
                accepted = False
                e_new = energy
                r_new = res
                for _ in range(MAX_HALVINGS):
                    for i in range(n_nodes):
                        if dof[i] >= 0:
                            for c in ti.static(range(dim)):
                                x[b, i, c] = x0[b, i, c] + alpha * step[b, dof[i] + c]
                    e_new, r_new = evaluate(x, load, rest, k_axial, is_string, law,
                                            law_params, ends, dof, tension, force, g, b, dim,
                                            nonlinear_law)
                    # Armijo; or, where Π cannot resolve the decrease (its rounding
                    # ~1e-13 |Π| exceeds α f·p near the solution), a smaller force
                    if (e_new - energy <= -ARMIJO * alpha * slope
                            or (ti.abs(e_new - energy) <= 1e-12 * (ti.abs(energy) + 1.0)
                                and r_new < res)):
                        accepted = True
                        break
                    alpha *= 0.5
                if not accepted:
                    for i in range(n_nodes):
                        for c in ti.static(range(3)):
                            x[b, i, c] = x0[b, i, c]
                    e_new, r_new = evaluate(x, load, rest, k_axial, is_string, law,
                                            law_params, ends, dof, tension, force, g, b, dim,
                                            nonlinear_law)
                    status[b] = FALLBACK
                    res = r_new
                    break
                energy = e_new
                res = r_new
                # (raising ε again after a shortened step was tried: 3 % more
                # iterations on GA lattices, no help on slack-dominated grids)
                slack_scale = ti.max(slack_scale * EPS_FACTOR, EPS_MIN)
                n_iter += 1
            iters[b] = n_iter
            residual[b] = res

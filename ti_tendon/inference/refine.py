"""Local refinement of a model's rest lengths: damped Gauss–Newton
(Levenberg–Marquardt) on the current tests — a memetic step beyond the paper
(evolution searches topology, gradients tune the parameters).

The paper calls the search gradient-free because topology (which links are
taut) is discrete.  But given a topology the data are smooth functions of the
rest lengths of the taut links, and the equilibrium's tangent gives their
derivatives (`ti_tendon.inference.tangent.rest_length_jacobian`: d(reactions,
input locations)/d(rest lengths), exact to first order while no link changes
between slack and taut).

One iteration, from a model r with equilibria under the T tests:

1. residuals e (the objective's `residuals`: per test, groups whose norms add
   up to ε_p) and their Jacobian J = ∂e/∂r (`residual_jacobian` of the
   tangent's derivatives), stacked over the tests and weighted so that least
   squares descends on ε itself, not on Σ ε_p² (`_irls_weights`: without them
   the steps lowered the squared residual and raised ε on winslow, whose ε is
   set by its worst test);
2. steps δ(λ) = −(JᵀJ + λ diag(JᵀJ))⁻¹ Jᵀe for the damping factors
   ``λ₀ × (1e-3, 1e-2, 1e-1, 1, 10)``, each capped to ``max_step`` × span per
   link and clamped to the config's ``clamp`` × span; plus steps of sequential
   linear programming on the linearised ε (`_minimax_steps`), which handle
   the max's kink that least squares cannot;
3. all candidates solved exactly on all tests in one batched solve, warm-started
   from the model's equilibria, at the search's tolerance;
4. the candidate with the lowest total error ε (the search's own fitness, not
   the least-squares proxy) is accepted if ε drops; λ₀ shrinks 10× on success
   and grows 10× on failure.  Stops after ``iterations`` or when no candidate
   improves three times in a row.

A refined model is never worse on the data than the model it started from (it
is accepted only if its ε is lower).  Slack links have zero derivatives, so
refinement never changes the topology; that remains evolution's job.
"""
from __future__ import annotations

import numpy as np

from .core import REACTION_FLOOR, Population, pair_errors, penalty, solve_pairs, total_error
from .lattice import Lattice
from .tangent import rest_length_jacobian

DAMPING = (1e-3, 1e-2, 1e-1, 1.0, 10.0)     # × λ₀: tried together in one batched solve
WEIGHTINGS = (0.0, 0.05, None)              # IRLS towards ε with the worst test(s) within 0 %
                                            # or 5 % of the max, and plain least squares: the
                                            # max makes ε a kink, and no one weighting won on
                                            # winslow, so all are tried (one batched solve)
LP_RADII = (0.001, 0.003, 0.01)             # trust radii of the minimax steps, × span
MAX_STEP = 0.02                             # largest change of a rest length per step, × span


def _irls_weights(e, eps, group_size: int, near: float) -> np.ndarray:
    """Weights (T, D) that make least squares descend on ε (see `refine`).

    ε = ½ mean_p ε_p + ½ max_p ε_p with ε_p = Σ_g ‖r_pg‖ (groups g of
    ``group_size`` residuals: a grounded node's reaction for the planar GA, the
    whole stacked row for estimation–exploration).  Its gradient with respect to
    r_pg is c_p r_pg / ‖r_pg‖, c_p = ½/T + ½ [p is a worst test]; the weighted
    sum Σ w_pg ‖r_pg‖² with w_pg = c_p / ‖r_pg‖ has the same gradient, so its
    Gauss–Newton step is a descent direction for ε (iteratively reweighted
    least squares)."""
    T, D = e.shape
    g = e.reshape(T, -1, group_size)
    norm = np.maximum(np.linalg.norm(g, axis=2), REACTION_FLOOR)          # (T, G)
    # the max is a kink: tests within ``near`` (relative) of the worst share its weight
    worst = eps >= (1.0 - near) * eps.max() if near is not None else np.zeros(T, bool)
    if not worst.any():                      # plain (unweighted) least squares
        return np.ones((T, D))
    c = 0.5 / T + 0.5 * worst / worst.sum()
    return np.repeat(c[:, None] / norm, group_size, axis=1).reshape(T, D)


def _minimax_steps(e, J, eps, group_size: int, rest, span, lo, hi, lam) -> list:
    """Steps of sequential linear programming on ε itself (kinks included).

    With ε_p linearised, ε_p(r + δ) ≈ ε_p + g_p · δ (g_p = Σ_g r_pgᵀ J_pg / ‖r_pg‖),
    minimise ½ mean_p (ε_p + g_p·δ) + ½ t subject to ε_p + g_p·δ ≤ t and |δ_l| ≤
    ρ span_l, for trust radii ρ = ``LP_RADII`` scaled by the damping's λ
    (scipy's HiGHS; a few ms for 72 links).  The max term is a kink that least
    squares cannot see; this step sees it."""
    from scipy.optimize import linprog

    T, D = e.shape
    L = len(rest)
    g = e.reshape(T, -1, group_size)
    norm = np.maximum(np.linalg.norm(g, axis=2), REACTION_FLOOR)          # (T, G)
    unit = (g / norm[..., None]).reshape(T, D)
    grad = np.einsum("td,tdl->tl", unit, J)                               # (T, L) dε_p/dr
    active = np.abs(grad).max(axis=0) > 0
    if not active.any():
        return []
    ga = grad[:, active]
    n = int(active.sum())
    c = np.concatenate([ga.mean(axis=0) * 0.5, [0.5]])                    # δ, t
    A = np.concatenate([ga, -np.ones((T, 1))], axis=1)                    # ε_p + g δ − t ≤ 0
    b = -np.asarray(eps, float)
    out = []
    scale = min(1.0, 1.0 / max(lam, 1e-12) ** 0.5) if lam > 1 else 1.0
    for rho in LP_RADII:
        cap = rho * scale * span[active]
        dlo = np.maximum(-cap, lo[active] - rest[active])
        dhi = np.minimum(cap, hi[active] - rest[active])
        bounds = list(zip(dlo, dhi)) + [(None, None)]
        res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
        if res.status != 0:
            continue
        d = np.zeros(L)
        d[active] = res.x[:n]
        out.append(np.clip(rest + d, lo, hi))
    return out


def refine(lattice: Lattice, rest, positions, tests, objective, config, *, iterations: int,
           lambda0: float = 1e-2, max_step: float = MAX_STEP):
    """Levenberg–Marquardt on genome ``rest`` (L,) whose equilibria under
    ``tests`` (T, n_inputs, 3) are ``positions`` (T, N, 3) (module docstring).

    Returns (pop: a one-model `Population` with its data on every test — the
    refined model, or the model re-solved if nothing improved —, record: dict
    with ``error_before``, ``error_after`` (ε), ``iterations``, ``accepted``,
    ``solved`` (networks))."""
    tests = np.asarray(tests, float)
    T = len(tests)
    ti = np.arange(T)
    rest = np.asarray(rest, float).copy()
    lo, hi = config.clamp[0] * lattice.span, config.clamp[1] * lattice.span
    sv = solve_pairs(lattice, np.repeat(rest[None], T, 0), tests, positions,
                     max_iter=config.max_iter, tol=config.tol, method=config.method)
    eps = pair_errors(objective, sv, ti)
    solved = T
    err0 = err = float(total_error(eps))
    lam, accepted, fails, it = float(lambda0), 0, 0, 0
    for it in range(1, iterations + 1):
        dR, dX = rest_length_jacobian(lattice, rest, sv.positions)
        J0 = objective.residual_jacobian(dR, dX, ti)                 # (T, D, L)
        e0 = objective.residuals(sv, ti)                             # (T, D)
        steps = []
        for near in WEIGHTINGS:
            w = np.sqrt(_irls_weights(e0, eps - penalty(sv), objective.group_size, near))
            J = (w[..., None] * J0).reshape(-1, lattice.n_links)
            e = (w * e0).reshape(-1)
            A = J.T @ J
            g = J.T @ e
            diag = np.diag(A).copy()
            active = diag > 0
            if not active.any():
                continue
            for f in DAMPING:
                M = A[np.ix_(active, active)] + lam * f * np.diag(diag[active])
                d = np.zeros(lattice.n_links)
                d[active] = -np.linalg.lstsq(M, g[active], rcond=None)[0]
                cap = max_step * lattice.span
                steps.append(np.clip(rest + np.clip(d, -cap, cap), lo, hi))
        steps += _minimax_steps(e0, J0, eps - penalty(sv), objective.group_size, rest,
                                lattice.span, lo, hi, lam)
        if not steps:
            break
        cand = np.array(steps)                                     # (S, L)
        S = len(cand)
        cs = solve_pairs(lattice, np.repeat(cand, T, axis=0), np.tile(tests, (S, 1, 1)),
                         np.tile(sv.positions, (S, 1, 1)), max_iter=config.max_iter,
                         tol=config.tol, method=config.method)
        solved += S * T
        ce = pair_errors(objective, cs, np.tile(ti, S)).reshape(S, T)
        tot = total_error(ce)
        k = int(np.argmin(np.where(np.isfinite(tot), tot, np.inf)))
        if tot[k] < err:
            rows = slice(k * T, (k + 1) * T)
            rest, eps, err = cand[k], ce[k], float(tot[k])
            sv = type(sv)(**{f: getattr(cs, f)[rows] for f in sv.__dataclass_fields__})
            accepted += 1
            fails = 0
            lam = max(lam * 0.1, 1e-8)
        else:
            fails += 1
            lam = min(lam * 10.0, 1e8)
            if fails >= 3:
                break
    pop = Population.from_solved(rest, sv, eps, 1, T)
    return pop, {"error_before": err0, "error_after": err, "iterations": it,
                 "accepted": accepted, "solved": int(solved)}


def refine_population(lattice: Lattice, pop: Population, tests, objective, config, *,
                      iterations: int) -> dict:
    """Refine ``pop``'s best model (`refine`) and put the result in its place
    when it is fitter (in place).  Returns the record (plus ``replaced``)."""
    i = pop.best_index()
    new, rec = refine(lattice, pop.rest[i], pop.positions[i], tests, objective, config,
                      iterations=iterations)
    replaced = bool(new.fitness[0] > pop.fitness[i])
    if replaced:
        pop.replace([i], new, [0])
    return {**rec, "replaced": replaced}

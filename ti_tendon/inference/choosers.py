"""Test choosers of estimation–exploration: a registry, one class each.

A chooser answers one question — which test next? — through one method,
``choose(ctx: ChoiceContext) -> Pick``.  The context holds what a run knows
(its populations, tests and observations so far, its configuration) and its
random streams (the candidate stream and the random-test stream); the `Pick`
holds the test, a JSON-able record of why, and — for the diagnosis in
`ti_tendon.inference.eea` — the candidates the chooser scored and their
(screened) scores.

`CHOOSERS` maps a registry name to the class; `get(name)` returns an
instance.  A new chooser is one class plus one line in `CHOOSERS`.  The
definitions (docs/eea.md, *Test choosers*) were written before any comparison:

* ``random`` — a random test from the run's random-test stream;
* ``disagreement`` — the candidate on which the fittest models of the first
  two populations disagree most (the paper's rule; `eea.choose_test`);
* ``committee`` — the candidate of largest RMS spread of the predictions of k
  (``EEAConfig.committee``, ≥ 5 by default) fit models of distinct topology;
* ``coverage`` — two-model disagreement × (1 − exp(−δ² / 2ℓ²)), δ the distance
  (N, all input forces stacked) to the nearest test already done, ℓ = 0.1 ×
  the magnitude range's width × √n_inputs.

Scores are in units of the target's RMS response over the tests so far
(d = (reactions / s_F, input displacements / s_u)).  Every scoring chooser
screens all candidates by a tangent prediction (`tangent_response`) and solves
exactly the ``candidate_verify`` best on every model (``candidate_mode =
"exact"``: all of them), then takes the largest exact score among the solved.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .core import REACTION_FLOOR, solve_pairs
from .tangent import nearest, tangent_response

__all__ = ["CHOOSERS", "ALIASES", "ChoiceContext", "Pick", "Chooser", "RandomChooser",
           "DisagreementChooser", "CommitteeChooser", "CoverageChooser", "get", "names",
           "committee_members", "stacked", "spread", "coverage_discount",
           "score_candidates"]


@dataclass
class ChoiceContext:
    """What a chooser may read.  ``pops``: the run's `core.Population` s;
    ``tests`` (T, n_inputs, 3) N and ``obs`` (`eea.Observation`) so far;
    ``rngs``: the run's streams (``"candidates"``, ``"random_tests"``)."""

    lattice: object
    target: object
    config: object
    pops: list
    tests: np.ndarray
    obs: object
    rngs: dict

    def candidates(self) -> np.ndarray:
        """``config.candidates`` tests from the candidate stream (C, n_inputs, 3)."""
        from .streams import candidates

        c = self.config
        return candidates(self.target, self.rngs["candidates"], c.candidates, c.test_space)

    def scales(self) -> tuple[float, float]:
        """(s_F, s_u): the target's RMS ‖reactions‖ and ‖input displacements‖ so far."""
        return self.obs.scales()


@dataclass
class Pick:
    """A chooser's answer: ``test`` (n_inputs, 3) N, ``record`` (JSON-able: why),
    and for the diagnosis ``candidates`` (C, n_inputs, 3) with ``scores`` (C,)
    (screened scores of every candidate; None for `random`) and ``models``
    (the genomes whose predictions were scored)."""

    test: np.ndarray
    record: dict
    candidates: np.ndarray | None = None
    scores: np.ndarray | None = None
    models: list = field(default_factory=list)


class Chooser:
    """The protocol: ``name`` and ``choose(ctx) -> Pick``."""

    name = ""

    def choose(self, ctx: ChoiceContext) -> Pick:   # pragma: no cover - protocol
        raise NotImplementedError


# ---- shared pieces -------------------------------------------------------------------
def stacked(reaction, displacement, scales) -> np.ndarray:
    """d = (reactions / s_F, input displacements / s_u) per row: (C, D)."""
    reac, disp = np.asarray(reaction, float), np.asarray(displacement, float)
    C = reac.shape[0]
    return np.concatenate([reac.reshape(C, -1) / scales[0], disp.reshape(C, -1) / scales[1]],
                          axis=1)


def spread(d) -> np.ndarray:
    """RMS spread of M models' stacked predictions d (M, C, D) about their mean:
    sqrt(mean_m ‖d_m − d̄‖²) (C,).  For M = 2 it is ½‖d_A − d_B‖."""
    d = np.asarray(d, float)
    return np.sqrt(((d - d.mean(axis=0)) ** 2).sum(axis=2).mean(axis=0))


def two_model_disagreement(d, measure: str = "scaled") -> np.ndarray:
    """‖d_A − d_B‖ (``"scaled"``) or ÷ ½(‖d_A‖ + ‖d_B‖) (``"relative"``) of d (2, C, D)."""
    num = np.linalg.norm(d[0] - d[1], axis=1)
    if measure == "scaled":
        return num
    den = 0.5 * (np.linalg.norm(d[0], axis=1) + np.linalg.norm(d[1], axis=1))
    return num / np.maximum(den, REACTION_FLOOR)


def coverage_length(target) -> float:
    """ℓ of the coverage discount, N: 0.1 × the magnitude range's width × √n_inputs."""
    lo, hi = target.random["magnitude"]
    return 0.1 * float(hi - lo) * np.sqrt(target.n_inputs)


def coverage_discount(candidates, tests, length: float) -> np.ndarray:
    """1 − exp(−δ² / 2ℓ²) (C,), δ the distance (N, all input forces stacked) from
    each candidate to the nearest test in ``tests``; 1 where there are none."""
    c = np.asarray(candidates, float).reshape(len(candidates), -1)
    t = np.asarray(tests, float).reshape(len(tests), -1)
    if len(t) == 0:
        return np.ones(len(c))
    d2 = ((c[:, None] - t[None]) ** 2).sum(axis=2).min(axis=1)
    return 1.0 - np.exp(-d2 / (2.0 * length ** 2))


def _anchor(pop, i, tests):
    return (tests, pop.positions[i], pop.reaction[i])


def score_candidates(lattice, models, anchors, cand, scales, score, *, mode: str,
                     verify: int, warm: str, max_iter: int, tol: float):
    """Score candidates (C, n_inputs, 3) by ``score(d (M, C', D), candidates
    (C', n_inputs, 3)) -> (C',)`` on M models (M, L) with ``anchors`` (per model: tests, positions,
    reactions — their equilibria so far).

    ``mode="linear"``: every candidate predicted by `tangent_response`, the
    ``verify`` best solved exactly on every model (one batched solve, model-major,
    warm-started by ``warm``: "linear" the prediction, "nearest" the nearest
    test's equilibrium); ``"exact"``: all solved.  Returns (index of the pick,
    screened scores (C,) — exact where solved —, converged (C,) on every model,
    seconds, sweeps)."""
    t0 = time.perf_counter()
    models = np.asarray(models, float)
    M = models.shape[0]
    cand = np.asarray(cand, float).reshape(-1, len(lattice.input_index), 3)
    C = cand.shape[0]
    x0 = lattice.model.positions[lattice.input_index][None]
    inp = lattice.input_index
    near = [nearest(a[0], cand) for a in anchors]
    pred = None
    if mode == "linear" or warm == "linear":
        pred = [tangent_response(lattice, models[m], a[1], a[2], a[0], cand, near[m])
                for m, a in enumerate(anchors)]
    if mode == "linear":
        d_lin = np.stack([stacked(p[0], p[1][:, inp] - x0, scales) for p in pred])
        s_lin = score(d_lin, cand)
        solve_idx = np.argsort(-s_lin, kind="stable")[:max(1, min(verify, C))]
    elif mode == "exact":
        solve_idx = np.arange(C)
    else:
        raise ValueError("mode must be 'exact' or 'linear'")
    S = len(solve_idx)
    if warm == "linear":
        st = np.concatenate([pred[m][1][solve_idx] for m in range(M)])
    else:
        st = np.concatenate([anchors[m][1][near[m][solve_idx]] for m in range(M)])
    sub = cand[solve_idx]
    pr = solve_pairs(lattice, np.repeat(models, S, axis=0), np.concatenate([sub] * M), st,
                     max_iter=max_iter, tol=tol)
    d_ex = np.stack([stacked(pr.reaction[m * S:(m + 1) * S],
                             pr.location[m * S:(m + 1) * S] - x0, scales) for m in range(M)])
    s_ex = score(d_ex, sub)
    ok_s = pr.converged.reshape(M, S).all(axis=0)
    scores = s_lin.copy() if mode == "linear" else np.zeros(C)
    ok = np.zeros(C, bool)
    scores[solve_idx], ok[solve_idx] = s_ex, ok_s
    pick = np.where(ok_s, s_ex, -np.inf) if ok_s.any() else s_ex
    k = int(solve_idx[int(np.argmax(pick))])
    return k, scores, ok, time.perf_counter() - t0, int(pr.iterations.sum())


def _scored_pick(ctx: ChoiceContext, name: str, members, score, extra=None) -> Pick:
    """Draw the candidates, score them on ``members`` [(population, index)] and
    pick (shared by the scoring choosers)."""
    c = ctx.config
    cand = ctx.candidates()
    models = [ctx.pops[p].rest[i] for p, i in members]
    anchors = [_anchor(ctx.pops[p], i, ctx.tests) for p, i in members]
    k, scores, ok, secs, sweeps = score_candidates(
        ctx.lattice, models, anchors, cand, ctx.scales(), score, mode=c.candidate_mode,
        verify=c.candidate_verify, warm=c.candidate_warm, max_iter=c.candidate_max_iter,
        tol=c.candidate_tol)
    rec = {"how": name, "choice_seconds": secs, "score": float(scores[k]),
           "score_median": float(np.median(scores)), "candidates_converged": int(ok.sum()),
           "candidate_sweeps": sweeps, "candidate_index": k,
           "models": [[int(p), int(i), float(ctx.pops[p].fitness[i])] for p, i in members]}
    rec.update(extra or {})
    return Pick(cand[k].copy(), rec, cand, scores, models)


def best_of_first_two(pops) -> list:
    """[(population, index)] of the fittest model of each of the first two
    populations (one entry if there is one population)."""
    return [(p, pops[p].best_index()) for p in range(min(2, len(pops)))]


def committee_members(pops, k: int) -> list:
    """k fit models of distinct topology [(population, index)]: the fittest of
    every population, then the fittest remaining of all populations whose
    taut-link pattern (tension > 0 on every test so far) differs from every
    member's, then (if too few patterns) the fittest remaining genomes not equal
    to a member's (docs/eea.md)."""
    members = [(p, pops[p].best_index()) for p in range(len(pops))][:k]
    pattern = lambda p, i: pops[p].tension[i] > 0.0
    order = sorted(((float(pops[p].fitness[i]), p, i) for p in range(len(pops))
                    for i in range(pops[p].size)), key=lambda x: (-x[0], x[1], x[2]))
    for _, p, i in order:
        if len(members) >= k:
            break
        if (p, i) in members:
            continue
        if all(not np.array_equal(pattern(p, i), pattern(q, j)) for q, j in members):
            members.append((p, i))
    for _, p, i in order:
        if len(members) >= k:
            break
        if (p, i) in members:
            continue
        if all(not np.array_equal(pops[p].rest[i], pops[q].rest[j]) for q, j in members):
            members.append((p, i))
    return members


# ---- the choosers ----------------------------------------------------------------------
class RandomChooser(Chooser):
    """A random test from the run's random-test stream."""

    name = "random"

    def choose(self, ctx: ChoiceContext) -> Pick:
        c = ctx.config
        return Pick(ctx.target.random_test(ctx.rngs["random_tests"], c.test_space),
                    {"how": "random"})


class DisagreementChooser(Chooser):
    """The candidate on which the fittest models of the first two populations
    disagree most (``config.disagreement``: scaled or relative)."""

    name = "disagreement"

    def choose(self, ctx: ChoiceContext) -> Pick:
        members = best_of_first_two(ctx.pops)
        if len(members) < 2:
            cand = ctx.candidates()
            return Pick(cand[0].copy(), {"how": "first candidate (one population)"})
        measure = ctx.config.disagreement
        pick = _scored_pick(ctx, self.name, members,
                            lambda d, cand: two_model_disagreement(d, measure))
        pick.record["disagreement"] = pick.record["score"]
        pick.record["disagreement_median"] = pick.record["score_median"]
        return pick


class CommitteeChooser(Chooser):
    """The candidate of largest RMS spread of k fit models' predictions (query by
    committee; the members: `committee_members`)."""

    name = "committee"

    def choose(self, ctx: ChoiceContext) -> Pick:
        members = committee_members(ctx.pops, int(ctx.config.committee))
        return _scored_pick(ctx, self.name, members, lambda d, cand: spread(d),
                            {"committee_size": len(members)})


class CoverageChooser(Chooser):
    """Two-model disagreement discounted by closeness to the tests done:
    ‖d_A − d_B‖ · (1 − exp(−δ² / 2ℓ²)) (`coverage_discount`, `coverage_length`)."""

    name = "coverage"

    def choose(self, ctx: ChoiceContext) -> Pick:
        members = best_of_first_two(ctx.pops)
        length = coverage_length(ctx.target)
        measure = ctx.config.disagreement

        def score(d, cand):
            return (two_model_disagreement(d, measure)
                    * coverage_discount(cand, ctx.tests, length))

        pick = _scored_pick(ctx, self.name, members, score, {"coverage_length": length})
        pick.record["discount"] = float(coverage_discount(pick.test[None], ctx.tests,
                                                          length)[0])
        return pick


CHOOSERS = {c.name: c for c in (RandomChooser, DisagreementChooser, CommitteeChooser,
                                CoverageChooser)}
ALIASES = {"intelligent": "disagreement"}      # the arm's name before issue 20


def names() -> list[str]:
    """The registered choosers' names."""
    return list(CHOOSERS)


def canonical_name(name: str) -> str:
    """A registry name (aliases resolved); `ValueError` for an unknown one."""
    name = ALIASES.get(name, name)
    if name not in CHOOSERS:
        raise ValueError(f"unknown test chooser {name!r}; known: {', '.join(CHOOSERS)}")
    return name


def get(name: str) -> Chooser:
    """An instance of the chooser registered as ``name`` (or an alias)."""
    return CHOOSERS[canonical_name(name)]()

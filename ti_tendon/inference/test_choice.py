"""Choosing the next test (estimation–exploration, `ti_tendon.inference.eea`):
the disagreement of two models' predictions over candidate tests, the test
that maximises it (screened by each model's tangent response, then verified
by full solves), and how spread a run's chosen tests are.  Units: N, mm."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .core import REACTION_FLOOR, solve_pairs
from .lattice import Lattice
from .tangent import nearest as _nearest
from .tangent import tangent_response
from .targets import Target


def _x0(lattice: Lattice) -> np.ndarray:
    """The lattice's input nodes at rest (n_inputs, 3)."""
    return lattice.model.positions[lattice.input_index]


MEASURES = ("scaled", "relative")


def disagreement(pred_a, pred_b, scales, measure: str = "scaled") -> np.ndarray:
    """Disagreement of two models' predictions on C tests (module docstring).

    ``pred_*`` = (reactions (C, G, 3), displacements or locations (C, n_inputs,
    3)); ``scales`` = (s_F, s_u), the target's RMS magnitudes over the tests so
    far.  With d the reactions / s_F and displacements / s_u stacked,
    ``"scaled"``: ``‖d_A − d_B‖``; ``"relative"``: ``‖d_A − d_B‖ / ½(‖d_A‖ +
    ‖d_B‖)``.  Returns (C,).  (Differences of locations are differences of
    displacements.)"""
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}")
    da, db = _stack(pred_a, scales), _stack(pred_b, scales)
    num = np.linalg.norm(da - db, axis=1)
    if measure == "scaled":
        return num
    den = 0.5 * (np.linalg.norm(da, axis=1) + np.linalg.norm(db, axis=1))
    return num / np.maximum(den, REACTION_FLOOR)


def _stack(pred, scales) -> np.ndarray:
    reac, disp = (np.asarray(p, float) for p in pred)
    C = reac.shape[0]
    return np.concatenate([reac.reshape(C, -1) / scales[0], disp.reshape(C, -1) / scales[1]],
                          axis=1)


def pick_candidate(dis, ok) -> int:
    """Index of the largest disagreement among candidates where both models
    converged (``ok``); among all if none did."""
    dis, ok = np.asarray(dis, float), np.asarray(ok, bool)
    return int(np.argmax(np.where(ok, dis, -np.inf) if ok.any() else dis))


@dataclass
class Choice:
    """The outcome of `choose_test`."""

    index: int                  # into the candidates
    test: np.ndarray            # (n_inputs, 3)
    disagreement: np.ndarray    # (C,)
    converged: np.ndarray       # (C,) both models converged
    seconds: float
    sweeps: int                 # relaxation sweeps, all candidate solves together

    def rank_of(self, index: int) -> int:
        """How many converged candidates disagree more than candidate ``index``
        (0: it is this choice's pick) — for auditing another choice against an
        exact one."""
        d = np.where(self.converged, self.disagreement, -np.inf)
        return int((d > d[index]).sum())


def choose_test(lattice: Lattice, models, candidates, scales, *, anchors=None,
                mode: str = "exact", verify: int = 16, warm: str = "nearest",
                max_iter: int = 600, tol: float = 1e-3, measure: str = "scaled") -> Choice:
    """The candidate test on which two models (2, L) disagree most.

    ``mode="exact"``: all candidates (C, n_inputs, 3) × both models in one
    batched solve.  ``mode="linear"``: both models' responses predicted by
    `tangent_response` from their equilibria under the tests so far
    (``anchors``), and only the ``verify`` candidates with the largest predicted
    disagreement solved exactly (one batched solve); the choice is the largest
    solved disagreement among them.  ``anchors``: per model (tests (T, n, 3),
    positions (T, N, 3), reactions (T, G, 3)) — the warm starts of the solves
    (``warm="nearest"``: the equilibrium under the nearest test;
    ``"linear"``: the tangent prediction; without anchors: the rest shape).
    ``measure``: see `disagreement`.
    Candidates where a model did not converge rank below the rest; the
    returned disagreement is exact for solved candidates, predicted (linear
    mode) for the others."""
    if mode not in ("exact", "linear"):
        raise ValueError("mode must be 'exact' or 'linear'")
    t0 = time.perf_counter()
    models = np.asarray(models, float)
    cand = np.asarray(candidates, float).reshape(-1, len(lattice.input_index), 3)
    C = cand.shape[0]
    x0 = _x0(lattice)[None]
    pred, near = None, None
    if anchors is not None:
        near = [_nearest(a[0], cand) for a in anchors]
    if mode == "linear" or (anchors is not None and warm == "linear"):
        if anchors is None:
            raise ValueError("linear predictions need anchors")
        pred = [tangent_response(lattice, models[m], a[1], a[2], a[0], cand, near[m])
                for m, a in enumerate(anchors)]
    if mode == "linear":
        inp = lattice.input_index
        dis_lin = disagreement((pred[0][0], pred[0][1][:, inp] - x0),
                               (pred[1][0], pred[1][1][:, inp] - x0), scales, measure)
        solve_idx = np.argsort(-dis_lin, kind="stable")[:max(1, min(verify, C))]
    else:
        solve_idx = np.arange(C)
    S = len(solve_idx)
    st = None
    if anchors is not None:
        if warm == "linear":
            st = np.concatenate([pred[m][1][solve_idx] for m in range(2)])
        else:
            st = np.concatenate([anchors[m][1][near[m][solve_idx]] for m in range(2)])
    rest = np.repeat(models, S, axis=0)                    # model-major
    sub = cand[solve_idx]
    pr = solve_pairs(lattice, rest, np.concatenate([sub, sub]), st, max_iter=max_iter, tol=tol)
    a = (pr.reaction[:S], pr.location[:S] - x0)
    b = (pr.reaction[S:], pr.location[S:] - x0)
    dis_s = disagreement(a, b, scales, measure)
    ok_s = pr.converged[:S] & pr.converged[S:]
    dis = dis_lin.copy() if mode == "linear" else np.zeros(C)
    ok = np.zeros(C, bool)
    dis[solve_idx], ok[solve_idx] = dis_s, ok_s
    k = int(solve_idx[pick_candidate(dis_s, ok_s)])
    return Choice(k, cand[k].copy(), dis, ok, time.perf_counter() - t0, int(pr.iterations.sum()))




def spread_of_tests(target: Target, tests, space: str = "declared") -> dict:
    """How a run's tests (T, n_inputs, 3) cover the test space.

    Per input, the force magnitudes' mean, min and max (N); over all inputs,
    ``edge_fraction`` — the share of magnitudes within 10 % of the range's
    width from either end (uniform draws: 0.2) — and ``low_fraction`` (the low
    end only, uniform: 0.1); ``coverage`` — the share of the 3^n_inputs cells of
    the magnitude box (each range cut in thirds) holding at least one test; and
    ``angle_deg`` (per input: mean and spread of the direction, degrees from
    +x); ``nearest_earlier`` (tests 2..T: the distance, N, all input forces
    stacked, to the nearest earlier test) and ``repeat_fraction`` (the share of
    those below 0.1 × the range's width)."""
    tests = np.asarray(tests, float).reshape(-1, target.n_inputs, 3)
    lo, hi = target.random["magnitude"]
    w = max(hi - lo, 1e-300)
    mags = np.linalg.norm(tests, axis=2)                       # (T, n)
    u = np.clip((mags - lo) / w, 0.0, 1.0)
    cells = {tuple(c) for c in np.minimum((u * 3).astype(int), 2).tolist()}
    flat = tests.reshape(len(tests), -1)
    near = [float(np.linalg.norm(flat[:k] - flat[k], axis=1).min()) for k in range(1, len(flat))]
    repeats = [d < 0.1 * w for d in near]
    ang = np.degrees(np.arctan2(tests[..., 1], tests[..., 0]))
    return {"n_tests": int(len(tests)),
            "magnitude_mean": mags.mean(axis=0).round(6).tolist(),
            "magnitude_min": mags.min(axis=0).round(6).tolist(),
            "magnitude_max": mags.max(axis=0).round(6).tolist(),
            "edge_fraction": float(((u < 0.1) | (u > 0.9)).mean()),
            "low_fraction": float((u < 0.1).mean()),
            "coverage": len(cells) / 3 ** target.n_inputs,
            "repeat_fraction": float(np.mean(repeats)) if repeats else None,
            "nearest_earlier": [round(d, 6) for d in near],
            "angle_deg": [[round(float(a.mean()), 3), round(float(np.ptp(a)), 3)]
                          for a in ang.T]}

"""Fitness of candidate lattices against the target's reactions (paper §II-B.2).

For data point (test) p with observed reactions F_oi at the grounded nodes and
a model's predicted reactions F'_oi under the same input forces:

    ε_p   = Σ_i |F'_oi − F_oi| / |F_oi|          (vector norms, i over grounded nodes)
    ε     = ½ · mean_p ε_p + ½ · max_p ε_p
    fitness = 1 − ε

The formulas, the non-convergence penalty and the population type live in
`ti_tendon.inference.core` (shared with estimation–exploration); this module
keeps the planar GA's entry points: `evaluate` solves a whole population under
all tests so far in one batched solve (network ``p * T + t`` is individual p
under test t), optionally warm started, and returns a `core.Population`
(``Evaluation`` is the same type).
"""
from __future__ import annotations

import numpy as np

from .core import (REACTION_FLOOR, Population, ReactionObjective, fitness_from_errors,
                   per_test_errors, total_error)
from .core import evaluate as _evaluate
from .lattice import Lattice

Evaluation = Population          # the planar GA's name for a population's data

__all__ = ["REACTION_FLOOR", "Evaluation", "evaluate", "fitness", "fitness_from_errors",
           "per_test_errors", "responses", "total_error"]


def fitness(predicted, observed) -> np.ndarray:
    """Fitness from predicted (..., T, G, 3) and observed (T, G, 3) reactions."""
    return fitness_from_errors(per_test_errors(predicted, observed))


class _Solve:
    def __init__(self, max_iter, tol, method):
        self.max_iter, self.tol, self.method = max_iter, tol, method


def responses(lattice: Lattice, rest, tests, start=None, *, max_iter: int = 2000,
              tol: float = 1e-5, method: str = "auto"):
    """Solve genomes (P, L) under tests (T, n_inputs, 3) in one batch.

    ``start``: (P, T, N, 3) warm-start positions or None (the lattice's rest
    shape).  Returns the solver `Result` with B = P·T networks, network
    ``p * T + t`` being genome p under test t."""
    from ..solver import State, solve

    rest = np.atleast_2d(np.asarray(rest, float))
    tests = np.asarray(tests, float).reshape(-1, len(lattice.input_index), 3)
    P, T = rest.shape[0], tests.shape[0]
    loads = np.broadcast_to(lattice.loads(tests)[None], (P, T, lattice.n_nodes, 3))
    kw = dict(rest_length=np.repeat(rest, T, axis=0), loads=loads.reshape(P * T, -1, 3),
              max_iter=max_iter, tol=tol, method=method)
    if start is not None:
        kw["state"] = State.at(np.asarray(start, float).reshape(P * T, lattice.n_nodes, 3))
    return solve(lattice.model, **kw)


def evaluate(lattice: Lattice, rest, tests, observed, start=None, *, max_iter: int = 2000,
             tol: float = 1e-5, method: str = "auto") -> Population:
    """Fitness of genomes (P, L) on tests (T, n_inputs, 3) with observed target
    reactions (T, G, 3), in one batched solve: a `Population` (``.eps`` (P, T)
    with the penalty, ``.fitness``, ``.reaction``, ``.location``, ``.positions``,
    ``.tension``, ``.converged``, ``.residual``, ``.iterations``)."""
    pop, _ = _evaluate(lattice, rest, tests, ReactionObjective(np.asarray(observed, float)),
                       _Solve(max_iter, tol, method), start)
    return pop

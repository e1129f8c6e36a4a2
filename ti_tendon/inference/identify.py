"""Identifiability check: refuse data that cannot depend on the network.

The searches compare a model's response to the target's.  If that response is
the same for *every* network, any lattice fits perfectly and the run reports
fitness 1 and held-out error 0 while learning nothing.  Two ways it happens:

1. **One grounded node and reactions only** (``ti-tendon infer``): equilibrium
   of the whole network fixes that node's reaction to minus the sum of the
   loads, whatever the network.  Refused at once (no solve needed).
2. **Reactions fixed by statics for another reason** (e.g. two grounded nodes
   and loads whose resultant passes through both, collinear with them): checked
   numerically — ``N_LATTICES`` very different random lattices (rest lengths
   uniform in 0.97–1.15 × span, fixed seeds) are solved under up to
   ``N_TESTS`` of the run's tests to 1e-8; if their data agree with each other
   to ``SPREAD_TOL`` of the data's magnitude on every test, the data cannot
   tell networks apart.  (A network-dependent quantity differs between such
   lattices at O(1) relative size; agreement to 1e-6 is statics.)

With input-node locations in the data (``ti-tendon explore``: ``locations=True``)
case 1 is identifiable (locations depend on the network) and only case 2's
numerical check runs, on reactions and displacements together.

`check_identifiable` raises `StudyError` (one line: why, and what data would
help); the CLI's ``--force`` skips it.  The check runs before any other work
of a run; it costs one batched solve of ``N_LATTICES × N_TESTS`` networks.
"""
from __future__ import annotations

import numpy as np

from ..errors import StudyError

N_LATTICES = 3
N_TESTS = 3
SPREAD_TOL = 1e-6


def _where(target) -> str:
    return f"{target.source or target.name}"


def data_spread(target, tests, *, locations: bool) -> float | None:
    """Largest relative spread, over ``tests``, of the data of ``N_LATTICES``
    random lattices (None when fewer than two converge on every test)."""
    from .core import solve_pairs
    from .lattice import build_lattice

    lattice = build_lattice(target)
    rng = np.random.default_rng(20071)            # fixed: the check is deterministic
    genomes = rng.uniform(0.97, 1.15, (N_LATTICES, lattice.n_links)) * lattice.span
    tests = np.asarray(tests, float)[:N_TESTS]
    T = len(tests)
    sv = solve_pairs(lattice, np.repeat(genomes, T, axis=0), np.tile(tests, (N_LATTICES, 1, 1)),
                     max_iter=50_000, tol=1e-8)
    x0 = lattice.model.positions[lattice.input_index]
    data = [sv.reaction.reshape(N_LATTICES, T, -1)]
    if locations:
        data.append((sv.location - x0[None]).reshape(N_LATTICES, T, -1))
    data = np.concatenate(data, axis=2)                       # (K, T, D)
    ok = sv.converged.reshape(N_LATTICES, T)
    spread = None
    for t in range(T):
        d = data[ok[:, t], t]
        if len(d) < 2:
            continue
        size = max(float(np.abs(d).max()), 1e-300)
        s = float(np.abs(d[:, None] - d[None]).max()) / size
        spread = s if spread is None else max(spread, s)
    return spread


def check_identifiable(target, tests=None, *, locations: bool = False) -> None:
    """Raise `StudyError` if the run's data (reactions; plus input locations
    with ``locations``) under ``tests`` (default: the target's first systematic
    or random tests) cannot depend on the network (module docstring)."""
    if target.n_grounded == 1 and not locations:
        raise StudyError(
            f"{_where(target)}: the data cannot identify the network — with one grounded "
            f"node ({target.grounded[0]!r}) its reaction is minus the sum of the loads for "
            "every network; ground a second node, or infer from input-node locations too "
            "(ti-tendon explore), or pass --force to run anyway")
    if tests is None:
        tests = (target.systematic_tests() if target.systematic is not None
                 else target.random_tests(np.random.default_rng(0), N_TESTS))
    spread = data_spread(target, tests, locations=locations)
    if spread is not None and spread < SPREAD_TOL:
        what = "reactions and input locations" if locations else "reactions"
        raise StudyError(
            f"{_where(target)}: the data cannot identify the network — the {what} of "
            f"{N_LATTICES} very different lattices agree to {spread:.1e} under the tests, "
            "so statics fixes them; use loads in other directions or more grounded nodes "
            "(reactions that depend on how the load is shared), or pass --force to run anyway")

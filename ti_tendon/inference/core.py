"""The evolutionary core shared by the planar GA and estimation–exploration.

* `Solved` / `solve_pairs` — B (genome, test) pairs in one batched solve.
* `Objective` — what a search fits: ``errors(solved, test_index) -> ε_p``
  (B,), non-negative, *before* the non-convergence penalty.  Two are defined:
  `ReactionObjective` (the planar GA's per-node reaction error, paper §II-B.2)
  and `StackedObjective` (estimation–exploration's stacked, scaled error of
  reactions and input displacements).  The total error of a model is
  ε = ½ mean_p ε_p + ½ max_p ε_p and its fitness 1 − ε for both.
* `penalty` — the non-convergence penalty, written once (below).
* `Population` — genomes and everything kept per individual and test; its
  per-individual fields are declared once (`Population.DATA`), and the
  checkpoint, concatenation, replacement and selection all iterate over them.
* `evaluate` — a population on tests (one batched solve); `extend` — on one
  more test.
* `staged_evaluate` — children solved stage by stage (below).
* `generation` — one deterministic-crowding generation of several
  populations, all their children in one staged evaluation per stage.

Non-convergence.  The searches cap the relaxation at ``max_iter`` sweeps so a
generation takes bounded time.  A (model, test) solve that has not converged by
then is not thrown away: its data are read from its last state, and its ε_p is
*increased by its relative residual* — the largest unbalanced force on a free
node divided by the largest input force of the test.  An equilibrium has
residual ≈ 0, so converged solves are unaffected; an unfinished one is charged
for how far from equilibrium its data were read, which ranks it below an
equally good converged model.  Children are warm-started from their parent's
state, so a lineage that survives keeps relaxing from where it stopped.

Staged evaluation (exact).  A child only matters if it beats the parent it
competes with, and ε_p ≥ 0, so after solving a child on a subset S of the T
tests ε ≥ ½ max_S ε_p + ½ Σ_S ε_p / T.  Children are solved first on their
rival's worst test, then on the next 2, 4, ... worst; a child whose bound
already exceeds its rival's ε is dropped.  Survivors are solved on every test,
so selection is exactly that of full evaluation (a test checks this).  With
``staged=False`` every child is solved on every test in one stage.  A child
that is an exact copy of its parent is not solved (it would change nothing).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .lattice import Lattice
from .operators import crowding_replace, make_children

REACTION_FLOOR = 1e-9      # N (or any norm): a divisor below this is treated as this


# ---- ε_p → ε → fitness ---------------------------------------------------------
def total_error(eps) -> np.ndarray:
    """ε = ½ mean_p ε_p + ½ max_p ε_p over the last axis (tests)."""
    eps = np.asarray(eps, float)
    return 0.5 * eps.mean(axis=-1) + 0.5 * eps.max(axis=-1)


def fitness_from_errors(eps) -> np.ndarray:
    """Fitness 1 − ε from per-test errors (..., T); NaN becomes −inf."""
    f = 1.0 - total_error(eps)
    return np.where(np.isfinite(f), f, -np.inf)


# ---- solving pairs ----------------------------------------------------------------
@dataclass
class Solved:
    """Solves of B (genome, test) pairs."""

    reaction: np.ndarray        # (B, G, 3) N
    location: np.ndarray        # (B, n_inputs, 3) input-node positions, mm
    positions: np.ndarray       # (B, N, 3) mm
    converged: np.ndarray       # (B,)
    residual: np.ndarray        # (B,) N
    iterations: np.ndarray      # (B,)
    peak: np.ndarray            # (B,) largest input force of the test, N
    tension: np.ndarray | None = None   # (B, L) N


def solve_pairs(lattice: Lattice, rest, tests, start=None, *, max_iter: int, tol: float,
                method: str = "auto") -> Solved:
    """Solve genome ``rest[b]`` (B, L) under test ``tests[b]`` (B, n_inputs, 3),
    warm-started from ``start`` (B, N, 3) or the lattice's rest shape, in one
    batched solve."""
    from ..solver import State, solve

    rest = np.asarray(rest, float).reshape(-1, lattice.n_links)
    tests = np.asarray(tests, float).reshape(-1, len(lattice.input_index), 3)
    B = rest.shape[0]
    N = lattice.n_nodes
    if B == 0:
        G, I = len(lattice.grounded_index), len(lattice.input_index)
        z = np.zeros
        return Solved(z((0, G, 3)), z((0, I, 3)), z((0, N, 3)), z(0, bool), z(0), z(0, int),
                      z(0), z((0, lattice.n_links)))
    kw = dict(rest_length=rest, loads=lattice.loads(tests), max_iter=max_iter, tol=tol,
              method=method)
    if start is not None:
        kw["state"] = State.at(np.asarray(start, float).reshape(B, N, 3))
    res = solve(lattice.model, **kw)
    pos = res.positions
    m = lattice.model
    if len(m.owner) == m.n_elements and np.array_equal(m.owner, np.arange(m.n_elements)):
        tension = res.tension_internal[:, : lattice.n_links].copy()   # one segment each: the
    else:                                                               # same numbers, no
        tension = res.tension.reshape(B, -1)[:, : lattice.n_links].copy()   # per-element loop
    return Solved(res.reaction[:, lattice.grounded_index], pos[:, lattice.input_index], pos,
                  res.converged.copy(), res.residual.copy(), res.iterations.copy(),
                  np.linalg.norm(tests, axis=2).max(axis=1), tension)


def penalty(solved: Solved) -> np.ndarray:
    """The non-convergence penalty (B,): 0 where converged, else the residual
    divided by the test's largest input force (module docstring)."""
    return np.where(solved.converged, 0.0,
                    solved.residual / np.maximum(solved.peak, REACTION_FLOOR))


# ---- objectives ---------------------------------------------------------------------
class Objective(Protocol):
    """What a search fits.  ``errors(solved, test_index)``: ε_p ≥ 0 (B,) of
    solved pairs against the target's data on test ``test_index[b]``, without
    the penalty (`penalty` is added by the core)."""

    def errors(self, solved: Solved, test_index) -> np.ndarray: ...


def per_test_errors(predicted, observed) -> np.ndarray:
    """The planar GA's ε_p = Σ_i |F'_oi − F_oi| / |F_oi| (paper §II-B.2):
    predicted (..., T, G, 3) and observed (T, G, 3) reactions → (..., T)."""
    predicted = np.asarray(predicted, float)
    observed = np.asarray(observed, float)
    num = np.linalg.norm(predicted - observed, axis=-1)
    den = np.maximum(np.linalg.norm(observed, axis=-1), REACTION_FLOOR)
    return (num / den).sum(axis=-1)


@dataclass
class ReactionObjective:
    """The planar GA's per-node reaction error against observed reactions (T, G, 3)."""

    observed: np.ndarray
    group_size = 3            # ε_p = Σ over grounded nodes of ‖one 3-vector of residuals‖

    def errors(self, solved: Solved, test_index) -> np.ndarray:
        t = np.asarray(test_index, int)
        return per_test_errors(solved.reaction, np.asarray(self.observed)[t])

    def residuals(self, solved: Solved, test_index) -> np.ndarray:
        """Least-squares residuals (B, G·3) whose norm per node is that node's
        term of ε_p (for refinement)."""
        t = np.asarray(test_index, int)
        obs = np.asarray(self.observed)[t]
        den = np.maximum(np.linalg.norm(obs, axis=-1, keepdims=True), REACTION_FLOOR)
        return ((solved.reaction - obs) / den).reshape(len(t), -1)

    def residual_jacobian(self, d_reaction, d_location, test_index) -> np.ndarray:
        """d(residuals)/d(rest) (B, G·3, L) from d(reactions) (B, G, 3, L)."""
        t = np.asarray(test_index, int)
        obs = np.asarray(self.observed)[t]
        den = np.maximum(np.linalg.norm(obs, axis=-1), REACTION_FLOOR)
        return (d_reaction / den[:, :, None, None]).reshape(len(t), -1, d_reaction.shape[-1])


@dataclass
class StackedObjective:
    """Estimation–exploration's ε_p = ‖d' − d‖ / ‖d‖ with d = (reactions / s_F,
    w · input displacements / s_u), s_F, s_u the norms of the first test's
    reactions and displacements (``scales``), w = ``location_weight``;
    ``observed_reaction`` (T, G, 3), ``observed_displacement`` (T, n_inputs, 3),
    ``rest_location`` (n_inputs, 3) the model's input nodes at rest."""

    observed_reaction: np.ndarray
    observed_displacement: np.ndarray
    scales: tuple
    location_weight: float
    rest_location: np.ndarray

    @property
    def group_size(self) -> int:
        """ε_p is the norm of the whole stacked row."""
        G, I = np.shape(self.observed_reaction)[1], np.shape(self.observed_displacement)[1]
        return 3 * G + (3 * I if self.location_weight else 0)

    def _blocks(self, reaction, location, t):
        B = len(t)
        sF, su = self.scales
        dm = [reaction.reshape(B, -1) / sF]
        do = [np.asarray(self.observed_reaction)[t].reshape(B, -1) / sF]
        if self.location_weight:
            w = float(self.location_weight) / su
            dm.append(w * (location - self.rest_location[None]).reshape(B, -1))
            do.append(w * np.asarray(self.observed_displacement)[t].reshape(B, -1))
        return np.concatenate(dm, axis=1), np.concatenate(do, axis=1)

    def errors(self, solved: Solved, test_index) -> np.ndarray:
        t = np.asarray(test_index, int)
        if len(t) == 0:
            return np.zeros(0)
        dm, do = self._blocks(solved.reaction, solved.location, t)
        return np.linalg.norm(dm - do, axis=1) / np.maximum(np.linalg.norm(do, axis=1),
                                                             REACTION_FLOOR)

    def residuals(self, solved: Solved, test_index) -> np.ndarray:
        """(B, D) with ‖row‖ = ε_p (for refinement)."""
        t = np.asarray(test_index, int)
        dm, do = self._blocks(solved.reaction, solved.location, t)
        return (dm - do) / np.maximum(np.linalg.norm(do, axis=1), REACTION_FLOOR)[:, None]

    def residual_jacobian(self, d_reaction, d_location, test_index) -> np.ndarray:
        t = np.asarray(test_index, int)
        B, L = len(t), d_reaction.shape[-1]
        sF, su = self.scales
        _, do = self._blocks(np.zeros((B,) + np.shape(self.observed_reaction)[1:]),
                             np.broadcast_to(self.rest_location,
                                             (B,) + np.shape(self.rest_location)), t)
        den = np.maximum(np.linalg.norm(do, axis=1), REACTION_FLOOR)[:, None, None]
        blocks = [d_reaction.reshape(B, -1, L) / sF]
        if self.location_weight:
            blocks.append(float(self.location_weight) / su * d_location.reshape(B, -1, L))
        return np.concatenate(blocks, axis=1) / den


def pair_errors(objective: Objective, solved: Solved, test_index) -> np.ndarray:
    """ε_p of solved pairs, non-convergence penalty included."""
    return objective.errors(solved, test_index) + penalty(solved)


# ---- populations ----------------------------------------------------------------------
def _data(doc):
    return field(metadata={"data": True, "doc": doc})


@dataclass
class Population:
    """Genomes and their data on every test so far (P individuals, T tests),
    with the stagnation state of the current test / cycle."""

    rest: np.ndarray = _data("(P, L) rest lengths, mm")
    eps: np.ndarray = _data("(P, T) ε_p, penalty included")
    positions: np.ndarray = _data("(P, T, N, 3) equilibria (warm starts), mm")
    reaction: np.ndarray = _data("(P, T, G, 3) reactions, N")
    location: np.ndarray = _data("(P, T, n_inputs, 3) input-node positions, mm")
    tension: np.ndarray = _data("(P, T, L) link tensions, N")
    converged: np.ndarray = _data("(P, T) bool")
    residual: np.ndarray = _data("(P, T) N")
    iterations: np.ndarray = _data("(P, T) sweeps")
    stagnant: int = 0
    generations: int = 0          # in the current test / cycle
    best_reference: float = -np.inf

    DATA = ()                     # filled in below: the per-individual fields
    COUNTERS = ("stagnant", "generations", "best_reference")

    @property
    def fitness(self) -> np.ndarray:
        return fitness_from_errors(self.eps)

    @property
    def size(self) -> int:
        return self.rest.shape[0]

    @property
    def n_tests(self) -> int:
        return self.eps.shape[1]

    @property
    def evaluations(self) -> int:
        """Network simulations behind the data: P × T."""
        return int(self.eps.size)

    def best_index(self) -> int:
        return int(np.argmax(self.fitness))

    def best(self) -> tuple[np.ndarray, float]:
        i = self.best_index()
        return self.rest[i].copy(), float(self.fitness[i])

    def done(self, config) -> bool:
        return self.stagnant >= config.stagnation or self.generations >= config.max_generations

    def reset_stagnation(self) -> None:
        self.stagnant, self.generations = 0, 0
        self.best_reference = float(self.fitness.max())

    # ---- construction -------------------------------------------------------
    @classmethod
    def from_solved(cls, rest, solved: Solved, eps, P: int, T: int) -> "Population":
        """Rows ``p * T + t`` of ``solved`` / ``eps`` as a (P, T) population."""
        sh = lambda a: np.asarray(a).reshape((P, T) + np.shape(a)[1:])
        return cls(np.array(rest, float).reshape(P, -1), sh(eps), sh(solved.positions),
                   sh(solved.reaction), sh(solved.location), sh(solved.tension),
                   sh(solved.converged), sh(solved.residual), sh(solved.iterations))

    def take(self, rows) -> "Population":
        """The individuals ``rows`` (copies; counters reset)."""
        return Population(**{f: np.array(getattr(self, f)[rows]) for f in self.DATA})

    @classmethod
    def concat(cls, parts, axis: int = 0) -> "Population":
        """Individuals (axis 0) or tests (axis 1; ``rest`` from the first part)."""
        out = {}
        for f in cls.DATA:
            if f == "rest" and axis == 1:
                out[f] = parts[0].rest
            else:
                out[f] = np.concatenate([getattr(p, f) for p in parts], axis=axis)
        return cls(**out)

    def replace(self, rows, other: "Population", other_rows) -> None:
        """Individuals ``rows`` become ``other``'s ``other_rows`` (in place)."""
        for f in self.DATA:
            getattr(self, f)[rows] = getattr(other, f)[other_rows]

    # ---- checkpoints --------------------------------------------------------
    def state(self, prefix: str) -> tuple[dict, dict]:
        """(counters, arrays keyed ``prefix + field``) for a checkpoint."""
        meta = {k: (float(v) if k == "best_reference" else int(v))
                for k in self.COUNTERS for v in [getattr(self, k)]}
        return meta, {f"{prefix}{f}": getattr(self, f) for f in self.DATA}

    @classmethod
    def from_state(cls, prefix: str, meta: dict, arrays: dict) -> "Population":
        p = cls(**{f: np.array(arrays[f"{prefix}{f}"]) for f in cls.DATA})
        p.stagnant, p.generations = int(meta["stagnant"]), int(meta["generations"])
        p.best_reference = float(meta["best_reference"])
        return p


Population.DATA = tuple(f.name for f in dataclasses.fields(Population)
                        if f.metadata.get("data"))


def empty_solved(lattice: Lattice, K: int, T: int) -> dict:
    """Zero-filled per-(child, test) arrays for K children × T tests."""
    N, L = lattice.n_nodes, lattice.n_links
    G, I = len(lattice.grounded_index), len(lattice.input_index)
    return {"eps": np.full((K, T), np.nan), "positions": np.zeros((K, T, N, 3)),
            "reaction": np.zeros((K, T, G, 3)), "location": np.zeros((K, T, I, 3)),
            "tension": np.zeros((K, T, L)), "converged": np.zeros((K, T), bool),
            "residual": np.zeros((K, T)), "iterations": np.zeros((K, T), int)}


# ---- evaluation -----------------------------------------------------------------------
def evaluate(lattice: Lattice, rest, tests, objective: Objective, config,
             start=None) -> tuple[Population, int]:
    """A `Population` of genomes (P, L) on tests (T, n_inputs, 3), one batched
    solve (network ``p * T + t`` is genome p under test t); ``start`` (P, T, N,
    3) warm starts or None; ``config``: ``max_iter``, ``tol``, ``method``.
    Returns it and the number of networks solved (P·T)."""
    rest = np.atleast_2d(np.asarray(rest, float))
    tests = np.asarray(tests, float).reshape(-1, len(lattice.input_index), 3)
    P, T = rest.shape[0], tests.shape[0]
    pi, ti = np.repeat(np.arange(P), T), np.tile(np.arange(T), P)
    st = None if start is None else np.asarray(start).reshape(P * T, lattice.n_nodes, 3)
    sv = solve_pairs(lattice, rest[pi], tests[ti], st, max_iter=config.max_iter,
                     tol=config.tol, method=config.method)
    eps = pair_errors(objective, sv, ti)
    return Population.from_solved(rest, sv, eps, P, T), P * T


def extend(lattice: Lattice, pop: Population, tests, objective: Objective, config,
           start=None) -> int:
    """Evaluate ``pop`` on the newest test (the last of ``tests``), warm-started
    from ``start`` (P, N, 3) or cold, and append its data in place.  Returns
    the networks solved."""
    tests = np.asarray(tests, float)
    T, P = len(tests), pop.size
    sv = solve_pairs(lattice, pop.rest, np.repeat(tests[-1:], P, axis=0), start,
                     max_iter=config.max_iter, tol=config.tol, method=config.method)
    eps = pair_errors(objective, sv, np.full(P, T - 1))
    new = Population.from_solved(pop.rest, sv, eps, P, 1)
    both = Population.concat([pop, new], axis=1)
    for f in Population.DATA:
        setattr(pop, f, getattr(both, f))
    return P


def stage_bounds(T: int) -> list[tuple[int, int]]:
    """Test-rank ranges of the staged evaluation: [0,1), [1,3), [3,7), ... up to T."""
    out, lo, size = [], 0, 1
    while lo < T:
        hi = min(T, lo + size)
        out.append((lo, hi))
        lo, size = hi, size * 2
    return out


def staged_evaluate(lattice: Lattice, kids, start, rival_eps, tests, objective: Objective,
                    config, staged: bool = True):
    """Children (K, L) against their rivals' per-test errors ``rival_eps`` (K, T),
    warm-started from ``start`` (K, T, N, 3) (module docstring).

    Returns (data: dict of (K, T, ...) arrays as `empty_solved`, with NaN ε_p
    where a child was not solved, alive (K,) bool: solved on every test,
    networks solved)."""
    tests = np.asarray(tests, float)
    kids = np.asarray(kids, float).reshape(-1, lattice.n_links)
    K, T = kids.shape[0], len(tests)
    data = empty_solved(lattice, K, T)
    alive = np.ones(K, bool)
    if K == 0:
        return data, alive, 0
    rival_total = total_error(rival_eps)
    order = np.argsort(-np.asarray(rival_eps), axis=1, kind="stable")   # worst test first
    solved = 0
    N = lattice.n_nodes
    for lo, hi in (stage_bounds(T) if staged else [(0, T)]):
        ci = np.nonzero(alive)[0]
        if len(ci) == 0:
            break
        cc = np.repeat(ci, hi - lo)
        tt = order[ci, lo:hi].reshape(-1)
        sv = solve_pairs(lattice, kids[cc], tests[tt], start[cc, tt].reshape(-1, N, 3),
                         max_iter=config.max_iter, tol=config.tol, method=config.method)
        solved += len(cc)
        data["eps"][cc, tt] = pair_errors(objective, sv, tt)
        for f in ("positions", "reaction", "location", "tension", "converged", "residual",
                  "iterations"):
            data[f][cc, tt] = getattr(sv, f)
        if hi < T:
            e = data["eps"][ci]
            done_e = np.where(np.isnan(e), 0.0, e)
            bound = 0.5 * done_e.max(axis=1) + 0.5 * done_e.sum(axis=1) / T
            # a child is dropped only when certainly worse (margin for rounding)
            hopeless = bound > rival_total[ci] * (1 + 1e-12) + 1e-15
            alive[ci[hopeless]] = False
    return data, alive, solved


def generation(rng: np.random.Generator, lattice: Lattice, pops: list, tests,
               objective: Objective, config, active=None) -> int:
    """One generation of deterministic crowding for the populations ``active``
    (default: every one that is not `Population.done`), all their children in
    one staged evaluation (`staged_evaluate`, ``config.staged``).  Children are
    made by `make_children` (population by population, in order), warm-started
    from the parent they were made from, and replace the parent they compete
    with when at least as fit.  Updates the populations (and their stagnation
    counters) in place; returns the number of networks solved."""
    tests = np.asarray(tests, float)
    T = len(tests)
    if active is None:
        active = [k for k, p in enumerate(pops) if not p.done(config)]
    jobs = [make_children(rng, pops[k].rest, lattice, config) for k in active]
    slots, childs = [], []                      # evaluated children: (job j, child c)
    for j, (_, _, _, changed) in enumerate(jobs):
        idx = np.nonzero(changed)[0]
        slots.append(np.full(len(idx), j, int))
        childs.append(idx)
    slots = np.concatenate(slots) if slots else np.zeros(0, int)
    childs = np.concatenate(childs) if childs else np.zeros(0, int)
    K = len(childs)
    N = lattice.n_nodes
    kids = np.array([jobs[j][0][c] for j, c in zip(slots, childs)]).reshape(K, lattice.n_links)
    rival_eps = np.array([pops[active[j]].eps[jobs[j][2][c]] for j, c in zip(slots, childs)]
                         ).reshape(K, T)
    start = np.array([pops[active[j]].positions[jobs[j][1][c]] for j, c in zip(slots, childs)]
                     ).reshape(K, T, N, 3)
    data, alive, solved = staged_evaluate(lattice, kids, start, rival_eps, tests, objective,
                                          config, staged=config.staged)
    for j, k in enumerate(active):
        pop = pops[k]
        _, _, rival, _ = jobs[j]
        mine = np.nonzero((slots == j) & alive)[0]
        if len(mine):
            r = rival[childs[mine]]
            win = crowding_replace(pop.fitness[r], fitness_from_errors(data["eps"][mine]))
            w, rw = mine[win], r[win]          # a parent is the rival of one child only
            pop.rest[rw] = kids[w]
            for f, arr in data.items():
                getattr(pop, f)[rw] = arr[w]
        pop.generations += 1
        best = float(pop.fitness.max())
        if best > pop.best_reference + config.stagnation_tol:
            pop.best_reference = best
            pop.stagnant = 0
        else:
            pop.stagnant += 1
    return solved

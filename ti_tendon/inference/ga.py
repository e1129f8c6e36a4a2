"""The genetic algorithm of planar inference (paper §II-B.3, §II-D): a thin user
of the evolutionary core (`ti_tendon.inference.core`).

* operators (`ti_tendon.inference.operators`, re-exported here):
  `init_population` — rest lengths uniform in ``init_range`` × span (with the
  default (0.97, 1.15) about a fifth of the links carry tension in the first
  equilibria: 18 % on ``a``, 23 % on ``winslow``); `mutate` — Gaussian point
  mutation of ~``mutation_links`` links by ``mutation_sigma`` × span, clamped;
  `crossover` — two-point patch swap; deterministic crowding
  (`crowding_pairing`, `crowding_replace`, `genome_distance`).
* objective: `core.ReactionObjective`, the paper's per-node reaction error.

`PlanarGA` runs the loop: each generation's children × all tests so far are
solved together (`core.generation`; staged when ``GAConfig.staged``), every
child warm-started from its parent's equilibria; the best fitness never
decreases within a test.  When the best fitness has not improved by more than
``stagnation_tol`` for ``stagnation`` generations (or after
``max_generations`` generations on the current data) `evolve` returns —
after an optional Levenberg–Marquardt refinement of the best model's rest
lengths (``GAConfig.refine`` iterations, `ti_tendon.inference.refine`) — and
the caller performs a new test on the target and calls `PlanarGA.add_test`.
Everything random comes from one ``Generator`` whose state is part of
`PlanarGA.state_dict`, so a run is reproducible by seed and can be resumed from
a checkpoint bit for bit.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..checkpoint import load_checkpoint, rng_from_state, rng_state, save_checkpoint
from .config import GAConfig
from .core import Population, ReactionObjective, evaluate, extend, generation
from .lattice import Lattice
from .operators import (crossover, crowding_pairing, crowding_replace, genome_distance,
                        init_population, mutate)

__all__ = ["GAConfig", "PlanarGA", "Snapshot", "crossover", "crowding_pairing",
           "crowding_replace", "genome_distance", "init_population", "load_checkpoint",
           "mutate", "save_checkpoint"]


@dataclass
class Snapshot:
    """The best individual at some generation (for recordings and figures)."""

    generation: int
    evaluations: int
    n_tests: int
    fitness: float
    rest: np.ndarray             # (L,)
    positions: np.ndarray        # (N, 3) its equilibrium under the latest test
    tension: np.ndarray          # (L,)

    FIELDS = ("generation", "evaluations", "n_tests", "fitness", "rest", "positions",
              "tension")


@dataclass
class PlanarGA:
    """Deterministic-crowding GA over lattice rest lengths (module docstring).

    Use: ``ga = PlanarGA.start(lattice, config, rng)``, then for each test
    ``ga.add_test(force_set, observed_reactions)`` and ``ga.evolve()``."""

    lattice: Lattice
    config: GAConfig
    rng: np.random.Generator
    genomes: np.ndarray                        # (P, L) before the first test, then pop.rest
    tests: np.ndarray                          # (T, n_inputs, 3)
    observed: np.ndarray                       # (T, G, 3)
    pop: Population | None = None
    generation: int = 0                        # total generations
    evaluations: int = 0                       # network simulations so far
    history: list = field(default_factory=list)      # (generation, evaluations, n_tests, best)
    snapshots: list = field(default_factory=list)    # Snapshot when the best changes
    solve_seconds: float = 0.0                 # in the core's evaluation + selection (v1: solves)
    refinements: list = field(default_factory=list)  # one dict per refinement

    @classmethod
    def start(cls, lattice: Lattice, config: GAConfig, rng: np.random.Generator) -> "PlanarGA":
        pop = init_population(rng, lattice, config.population, config)
        G = len(lattice.grounded_index)
        return cls(lattice, config, rng, pop, np.zeros((0, len(lattice.input_index), 3)),
                   np.zeros((0, G, 3)))

    # ---- queries ----------------------------------------------------------
    @property
    def population(self) -> np.ndarray:
        """(P, L) rest lengths, mm."""
        return self.genomes if self.pop is None else self.pop.rest

    @property
    def evaluation(self) -> Population | None:
        """The population's data on the tests so far (None before the first)."""
        return self.pop

    @property
    def n_tests(self) -> int:
        return self.tests.shape[0]

    @property
    def fitness(self) -> np.ndarray:
        return self.pop.fitness

    @property
    def stagnant(self) -> int:
        return self.pop.stagnant if self.pop is not None else 0

    @property
    def generation_in_test(self) -> int:
        return self.pop.generations if self.pop is not None else 0

    @property
    def best_reference(self) -> float:
        return self.pop.best_reference if self.pop is not None else -np.inf

    def objective(self) -> ReactionObjective:
        return ReactionObjective(self.observed)

    def best_index(self) -> int:
        return self.pop.best_index()

    def best(self) -> tuple[np.ndarray, float]:
        """(rest lengths (L,), fitness) of the best individual."""
        return self.pop.best()

    def presence(self) -> np.ndarray:
        """(L,) fraction of the population in which each link carries tension in
        at least one test so far (link-presence likelihood)."""
        return (self.pop.tension.max(axis=1) > 0).mean(axis=0)

    def is_stagnant(self) -> bool:
        return self.pop.done(self.config)

    # ---- steps ------------------------------------------------------------
    def _timed(self, fn, *a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        self.solve_seconds += time.perf_counter() - t0
        return out

    def add_test(self, test, observed) -> None:
        """Add a test (n_inputs, 3) and the target's reactions to it (G, 3); the
        population is evaluated on it (warm-started from each individual's
        equilibrium under the previous test)."""
        test = np.asarray(test, float).reshape(1, -1, 3)
        observed = np.asarray(observed, float).reshape(1, -1, 3)
        self.tests = np.concatenate([self.tests, test])
        self.observed = np.concatenate([self.observed, observed])
        if self.pop is None:
            self.pop, n = self._timed(evaluate, self.lattice, self.genomes, self.tests,
                                      self.objective(), self.config)
        else:
            n = self._timed(extend, self.lattice, self.pop, self.tests, self.objective(),
                            self.config, self.pop.positions[:, -1])
        self.evaluations += n
        self.pop.reset_stagnation()
        self._record(force_snapshot=True)

    def step(self) -> None:
        """One generation of deterministic crowding (`core.generation`)."""
        self.evaluations += self._timed(generation, self.rng, self.lattice, [self.pop],
                                        self.tests, self.objective(), self.config, active=[0])
        self.generation += 1
        self._record()

    def evolve(self, callback=None) -> None:
        """Run generations until stagnant (`is_stagnant`); ``callback(ga)`` after
        each; then refine the best model if ``config.refine``."""
        while not self.is_stagnant():
            self.step()
            if callback is not None:
                callback(self)
        if self.config.refine:
            self.refine_best()

    def refine_best(self) -> dict:
        """Levenberg–Marquardt on the best model's rest lengths on the tests so
        far (`ti_tendon.inference.refine.refine_population`); the refined model
        replaces it when fitter.  Returns the refinement's record."""
        from .refine import refine_population

        rec = self._timed(refine_population, self.lattice, self.pop, self.tests,
                          self.objective(), self.config, iterations=self.config.refine)
        self.evaluations += rec["solved"]
        rec = {"n_tests": self.n_tests, **rec}
        self.refinements.append(rec)
        self._record()
        return rec

    def _record(self, force_snapshot: bool = False) -> None:
        i = self.best_index()
        f = float(self.pop.fitness[i])
        self.history.append((self.generation, self.evaluations, self.n_tests, f))
        last = self.snapshots[-1] if self.snapshots else None
        if force_snapshot or last is None or not np.array_equal(last.rest, self.pop.rest[i]):
            self.snapshots.append(Snapshot(self.generation, self.evaluations, self.n_tests, f,
                                           self.pop.rest[i].copy(),
                                           self.pop.positions[i, -1].copy(),
                                           self.pop.tension[i, -1].copy()))

    # ---- checkpoints ------------------------------------------------------
    def state_dict(self) -> tuple[dict, dict]:
        """Everything needed to continue exactly, as (meta, arrays): ``meta`` is
        plain JSON-able data (config, counters, the RNG's bit-generator state),
        ``arrays`` a flat dict of numpy arrays (population, tests, data,
        history, snapshots) — so a checkpoint needs no pickle."""
        meta = {"config": self.config.to_dict(), "rng": rng_state(self.rng),
                "generation": self.generation, "evaluations": self.evaluations,
                "solve_seconds": self.solve_seconds, "refinements": self.refinements,
                "has_evaluation": self.pop is not None}
        arrays = {"genomes": self.population, "tests": self.tests, "observed": self.observed,
                  "history": np.array(self.history, float).reshape(-1, 4)}
        if self.pop is not None:
            meta["pop"], pa = self.pop.state("pop.")
            arrays.update(pa)
        for f in Snapshot.FIELDS:
            arrays[f"snap.{f}"] = np.array([getattr(s, f) for s in self.snapshots])
        return meta, arrays

    @classmethod
    def from_state_dict(cls, lattice: Lattice, meta: dict, arrays: dict) -> "PlanarGA":
        """Rebuild a `PlanarGA` from `state_dict` output."""
        pop = Population.from_state("pop.", meta["pop"], arrays) if meta["has_evaluation"] \
            else None
        history = [(int(g), int(e), int(t), float(b)) for g, e, t, b in arrays["history"]]
        snaps = []
        for k in range(len(arrays["snap.generation"])):
            v = {f: arrays[f"snap.{f}"][k] for f in Snapshot.FIELDS}
            snaps.append(Snapshot(int(v["generation"]), int(v["evaluations"]),
                                  int(v["n_tests"]), float(v["fitness"]), np.array(v["rest"]),
                                  np.array(v["positions"]), np.array(v["tension"])))
        return cls(lattice, GAConfig.from_dict(meta["config"]), rng_from_state(meta["rng"]),
                   np.array(arrays["genomes"]), np.array(arrays["tests"]),
                   np.array(arrays["observed"]), pop, int(meta["generation"]),
                   int(meta["evaluations"]), history, snaps, float(meta["solve_seconds"]),
                   list(meta.get("refinements", [])))

"""Estimation–exploration inference (paper §II-E, Fig. 11): two coevolving model
populations and tests chosen to make their best models disagree — a thin user
of the evolutionary core (`ti_tendon.inference.core`).

One *cycle* of a run (`EEARun.cycle`):

1. a test is performed on the target — the first one random; after that the
   one the run's *arm* chooses: the arm is a test chooser's registry name
   (`ti_tendon.inference.choosers`: ``disagreement`` — the candidate test, of
   ``candidates`` random ones drawn from the test space
   ``EEAConfig.test_space``, on which the best models of the two populations
   disagree most, the paper's rule and issue 12's ``intelligent`` arm;
   ``committee``, ``coverage``; ``random``), with the diagnosis of its
   scores against the true error (`EEARun.diagnose_pick`, ``config.diagnose``);
2. every population restarts from its best model (``restart="own"``) or
   from the single best model of all populations (``"shared"``, the paper's
   words) plus ``population − 1`` new random ones (`restart`; the first cycle
   starts from random populations) and every model is evaluated on all the
   data so far;
3. each population evolves by deterministic crowding (`core.generation`: both
   populations' children in one staged, batched solve per stage) until its best
   fitness has not improved (by more than ``stagnation_tol``) for
   ``stagnation`` generations (or after ``max_generations``); with
   ``EEAConfig.refine`` each population's best model is then refined by
   Levenberg–Marquardt (`ti_tendon.inference.refine`);
4. the objective error of the best model of the two (`objective_error`) is
   measured on ``heldout`` random tests the algorithm never sees (both forms:
   ``EEAConfig.objective`` says which is the record's ``error``).

The first cycle does not depend on the arm (both arms of a run share the
random streams of the first test and the starting populations), so a study
computes it once and gives both arms its result (`EEARun.as_arm`).

Data of a test.  The paper's tests return the reaction forces at the grounded
nodes *and* the locations of the input nodes, so the fitness uses both
(`core.StackedObjective`): with d_p = (F_p / s_F, w · u_p / s_u) — the
reactions at all grounded nodes and the displacements of all input nodes from
rest, stacked, each block divided by its norm in the first test (s_F, s_u: N and
mm made commensurate, fixed for the run) and ``w`` = ``location_weight`` —
ε_p = ‖d'_p − d_p‖ / ‖d_p‖ plus the core's non-convergence penalty; ε = ½ mean_p
ε_p + ½ max_p ε_p and fitness = 1 − ε.  (The planar GA's per-node sum Σ_i |ΔF_i| /
|F_i| blows up where a grounded node or an input barely moves or carries
little, and the intelligent tests go exactly there; the stacked form does not,
and it is the objective error's form.)

Variation (`ti_tendon.inference.operators.make_children`): Gaussian crossover
with probability ``crossover_rate`` (per link ``a + w (b − a)``, w ~ N(0,
``crossover_sigma``²)), then mutation with probability ``mutation_rate``.

Disagreement of two models on a test (`disagreement`): their predicted reactions
and input displacements stacked into d = (F / s_F, u / s_u), s_F and s_u the
target's RMS magnitudes over the tests so far.  ``measure="scaled"`` (the
default): ``‖d_A − d_B‖`` — the disagreement in units of the target's typical
response.  ``measure="relative"`` (v1): ``‖d_A − d_B‖ / ½(‖d_A‖ + ‖d_B‖)``,
which divides by the candidates' own magnitude and so prefers light loads,
where both responses are small (64 % of v1's chosen forces sat within 0.1 N of
the range's edges, mostly the low end; docs/eea.md).  Candidates on which either
model has not converged rank below all others.

Choosing the test (`choose_test`).  ``candidate_mode="exact"`` solves every
candidate on both models in one batched solve (4000 lattices: seconds on a
2-core CPU).  ``"linear"`` (the default) predicts every candidate's response
from each model's equilibria under the tests so far (`tangent_response`: the
tangent stiffness of the taut links at the nearest test's equilibrium, one
linear step), then solves only the ``candidate_verify`` most promising
candidates exactly (one batched solve, warm-started from the prediction) and
takes the largest solved disagreement; ``candidate_audit`` also runs the exact
mode and records where the fast pick ranks.

Objective error of a model: `ti_tendon.inference.objective`.

Everything random comes from ``numpy`` Generators whose states are part of
`EEARun.state_dict`, so a run is reproducible by seed and resumes bit for bit.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..checkpoint import rng_from_state, rng_state
from .config import EEAConfig, json_ready
from .core import (Population, Solved, StackedObjective, fitness_from_errors,
                   solve_pairs, stage_bounds, total_error)
from .core import evaluate as _evaluate
from .core import extend as _extend
from .core import generation as _generation
from .core import pair_errors as _pair_errors
from .lattice import Lattice
from .objective import (Heldout, Observation, make_heldout, objective_error, objective_from,
                        observe, paper_objective_from)
from .operators import gaussian_crossover, init_population
from .tangent import nearest as _nearest
from .tangent import tangent_response, tangent_stiffness
from .targets import Target
from .test_choice import (_x0, choose_test, disagreement, pick_candidate,
                          spread_of_tests)

ARMS = ("disagreement", "random")   # the default arms: test choosers by name (choosers.py)

__all__ = ["ARMS", "EEAConfig", "EEARun", "Heldout", "Observation", "Population",
           "choose_test", "disagreement", "evaluate_population", "gaussian_crossover",
           "generation", "json_ready", "make_heldout", "objective_error", "objective_from",
           "observe", "pair_errors", "pick_candidate", "restart", "solve_pairs",
           "stage_bounds", "tangent_response", "tangent_stiffness", "spread_of_tests",
           "total_error", "fitness_from_errors"]


# ---- the objective and the population -------------------------------------------
def objective_for(obs: Observation, location_weight: float, rest_location) -> StackedObjective:
    """The run's `core.StackedObjective` on the observations so far."""
    return StackedObjective(obs.reaction, obs.displacement, obs.fitness_scales(),
                            float(location_weight), np.asarray(rest_location, float))


def pair_errors(pairs: Solved, obs: Observation, test_index, location_weight: float,
                rest_location=None) -> np.ndarray:
    """ε_p (B,) of solved pairs against the observation of test ``test_index[b]``:
    ``‖d' − d‖ / ‖d‖`` with d = (reactions / s_F, w · input displacements / s_u)
    (`Observation.fitness_scales`; ``w`` = ``location_weight``), plus the
    non-convergence penalty.  ``rest_location`` (n_inputs, 3): the model's input
    nodes at rest (default: the target's)."""
    if len(np.asarray(test_index)) == 0:
        return np.zeros(0)
    x0 = obs.location[0] - obs.displacement[0] if rest_location is None else rest_location
    return _pair_errors(objective_for(obs, location_weight, x0), pairs, test_index)


def evaluate_population(lattice: Lattice, rest, tests, obs: Observation, config: EEAConfig,
                        start=None) -> tuple[Population, int]:
    """A `Population` of genomes (P, L) on all tests (one batched solve);
    ``start`` (P, T, N, 3) warm starts or None.  Returns it and the number of
    networks solved."""
    return _evaluate(lattice, rest, tests, objective_for(obs, config.location_weight,
                                                         _x0(lattice)), config, start)


def add_test(lattice: Lattice, pop: Population, tests, obs: Observation,
             config: EEAConfig) -> int:
    """Evaluate a population on the newest test (the last of ``tests``), warm
    started from each individual's equilibrium under its nearest earlier test;
    appends to its data in place.  Returns the number of networks solved."""
    tests = np.asarray(tests, float)
    start = pop.positions[:, _nearest(tests[:-1], tests[-1:])[0]] if len(tests) > 1 else None
    return _extend(lattice, pop, tests, objective_for(obs, config.location_weight,
                                                      _x0(lattice)), config, start)


def restart(rng: np.random.Generator, lattice: Lattice, pop: Population, tests,
            obs: Observation, config: EEAConfig) -> tuple[Population, int]:
    """The population's best model (its data on the newest test added) plus
    ``population − 1`` new random models evaluated on all tests (cold).  The
    best model is row 0.  Returns the new population and the networks solved."""
    tests = np.asarray(tests, float)
    i = pop.best_index()
    keep = pop.take(slice(i, i + 1))
    solved = 0
    if keep.n_tests < len(tests):
        solved += add_test(lattice, keep, tests, obs, config)
    fresh = init_population(rng, lattice, config.population - 1, config)
    new, n = evaluate_population(lattice, fresh, tests, obs, config)
    out = Population.concat([keep, new])
    out.reset_stagnation()
    return out, solved + n


def generation(rng: np.random.Generator, lattice: Lattice, pops: list, tests,
               obs: Observation, config: EEAConfig) -> int:
    """One generation of deterministic crowding for every population that is not
    done (`core.generation` with the run's objective).  Returns the networks
    solved."""
    return _generation(rng, lattice, pops, tests,
                       objective_for(obs, config.location_weight, _x0(lattice)), config)


# ---- a run ------------------------------------------------------------------------
def run_seeds(seed: int, run_index: int) -> dict:
    """The random streams of run ``run_index`` (shared by both arms: the same
    starting populations and first test, so the arms are paired)."""
    ss = lambda *key: np.random.SeedSequence(int(seed), spawn_key=(1, int(run_index)) + key)
    return {"ga": ss(0), "first": ss(1), "random_tests": ss(2), "candidates": ss(3)}


@dataclass
class EEARun:
    """One run of one arm (``intelligent`` or ``random``): see the module docstring.

    Use: ``run = EEARun.start(target, lattice, config, arm, seed, run_index,
    heldout)``, then ``run.cycle()`` once per test."""

    target: Target
    lattice: Lattice
    config: EEAConfig
    arm: str
    seed: int
    run_index: int
    heldout: Heldout
    rngs: dict
    pops: list = field(default_factory=list)
    tests: np.ndarray | None = None
    obs: Observation | None = None
    records: list = field(default_factory=list)    # one dict per cycle (per test)
    evaluations: int = 0

    @classmethod
    def start(cls, target, lattice, config, arm, seed, run_index, heldout) -> "EEARun":
        from .choosers import canonical_name

        canonical_name(arm)                   # ValueError for an unknown chooser
        rngs = {k: np.random.default_rng(s) for k, s in run_seeds(seed, run_index).items()}
        return cls(target, lattice, config, arm, int(seed), int(run_index), heldout, rngs,
                   tests=np.zeros((0, target.n_inputs, 3)),
                   obs=Observation.empty(target.n_grounded, target.n_inputs))

    @property
    def n_tests(self) -> int:
        return len(self.tests)

    @property
    def errors(self) -> list:
        return [r["error"] for r in self.records]

    def best(self) -> tuple[int, np.ndarray, float]:
        """(population index, genome, fitness) of the best model of all populations."""
        bests = [p.best() for p in self.pops]
        k = int(np.argmax([f for _, f in bests]))
        return k, bests[k][0], bests[k][1]

    def objective(self) -> StackedObjective:
        return objective_for(self.obs, self.config.location_weight, _x0(self.lattice))

    def next_test(self) -> tuple[np.ndarray, dict]:
        """The next test to perform and a record of how it was chosen: the
        first test random (shared by every arm of the run), then the arm's
        chooser (`ti_tendon.inference.choosers`), then — with
        ``config.diagnose`` — the diagnosis of its scores (`diagnose_pick`)."""
        from .choosers import ChoiceContext, best_of_first_two, get

        t, c = self.target, self.config
        if self.n_tests == 0:
            return t.random_test(self.rngs["first"], c.test_space), {"how": "random (first)"}
        ctx = ChoiceContext(self.lattice, t, c, self.pops, self.tests, self.obs, self.rngs)
        pick = get(self.arm).choose(ctx)
        how = dict(pick.record)
        if (c.candidate_audit and c.candidate_mode != "exact" and how["how"] == "disagreement"
                and pick.candidates is not None):
            members = best_of_first_two(self.pops)
            models = [self.pops[p].rest[i] for p, i in members]
            anchors = [(self.tests, self.pops[p].positions[i], self.pops[p].reaction[i])
                       for p, i in members]
            ex = choose_test(self.lattice, models, pick.candidates, self.obs.scales(),
                             mode="exact", anchors=anchors, warm=c.candidate_warm,
                             max_iter=c.candidate_max_iter, tol=c.candidate_tol,
                             measure=c.disagreement)
            k = how["candidate_index"]
            how["audit"] = {"exact_index": ex.index,
                            "exact_max": float(ex.disagreement[ex.index]),
                            "chosen_exact": float(ex.disagreement[k]),
                            "chosen_rank": ex.rank_of(k), "exact_seconds": ex.seconds}
        if c.diagnose and pick.scores is not None:
            t0 = time.perf_counter()
            how["diagnosis"] = self.diagnose_pick(pick)
            how["diagnosis_seconds"] = time.perf_counter() - t0
        return pick.test, how

    def diagnose_pick(self, pick) -> dict:
        """Score against truth (docs/eea.md, *Test choosers*): the first
        ``config.diagnose`` of the chooser's candidates solved exactly on the
        target and on the run's best model; the Spearman rank correlation
        between the chooser's (screened) score and the best model's true error
        on them — the run's objective error per test (``config.objective``:
        `objective_from` with the target's RMS scales over these candidates,
        or `paper_objective_from`), with both forms' ρ beside it — and the
        overlap of their top 10 %.  Reads the target; changes nothing of the
        run.  (Studies before this form was added diagnosed the normalised
        form under either objective.)"""
        from scipy import stats

        c, lat = self.config, self.lattice
        D = min(int(c.diagnose), len(pick.candidates))
        cand, score = pick.candidates[:D], np.asarray(pick.scores[:D], float)
        t = self.target                  # solved directly: a candidate that leaves a ground
        res = t.solve(cand)              # unloaded is diagnosed, not refused (`observe`)
        loc = res.positions[:, t.input_index]
        truth = Heldout(cand, Observation(res.reaction[:, t.grounded_index], loc,
                                          loc - t.model.positions[t.input_index][None]))
        k, rest, _ = self.best()
        i = self.pops[k].best_index()
        start = self.pops[k].positions[i, _nearest(self.tests, cand)]
        pr = solve_pairs(lat, np.repeat(rest[None], D, axis=0), cand, start,
                         max_iter=c.heldout_max_iter, tol=c.heldout_tol)
        disp = pr.location - _x0(lat)[None]
        forms = {"normalised": objective_from(pr.reaction, disp, truth),
                 "paper": paper_objective_from(pr.reaction, disp, truth)}
        ok = pr.converged & res.converged & np.isfinite(score)

        def rho_of(err):
            if ok.sum() > 2 and np.ptp(score[ok]) > 0 and np.ptp(err[ok]) > 0:
                return float(stats.spearmanr(score[ok], err[ok]).statistic)
            return None

        err = forms[c.objective]                    # the run's objective, per test
        rho = rho_of(err)
        top = max(1, D // 10)
        a = set(np.argsort(-score, kind="stable")[:top].tolist())
        b = set(np.argsort(-err, kind="stable")[:top].tolist())
        return {"spearman": rho, "objective": c.objective,
                "spearman_normalised": rho_of(forms["normalised"]),
                "spearman_paper": rho_of(forms["paper"]), "n": int(D),
                "converged": int(ok.sum()),
                "top10_overlap": len(a & b), "top10_size": top,
                "error_max": float(err.max()), "error_median": float(np.median(err)),
                "score": score.round(6).tolist(), "true_error": err.round(6).tolist()}

    def cycle(self, on_generation=None) -> dict:
        """Perform the next test on the target, restart, evolve to stagnation
        (then refine, with ``config.refine``) and measure the objective error;
        returns (and appends) the cycle's record."""
        c, lat = self.config, self.lattice
        t0 = time.perf_counter()
        test, how = self.next_test()
        obs = observe(self.target, test[None])
        self.tests = np.concatenate([self.tests, test[None]])
        self.obs = self.obs.append(obs)
        ga = self.rngs["ga"]
        solved = 0
        if not self.pops:
            for _ in range(c.n_populations):
                rest = init_population(ga, lat, c.population, c)
                p, n = evaluate_population(lat, rest, self.tests, self.obs, c)
                self.pops.append(p)
                solved += n
        else:
            new = []
            kb = self.best()[0]                 # "shared": every population from the best
            for p in self.pops:
                src = self.pops[kb] if c.restart == "shared" else p
                q, n = restart(ga, lat, src, self.tests, self.obs, c)
                new.append(q)
                solved += n
            self.pops = new
        for p in self.pops:
            p.reset_stagnation()
        gens = 0
        while not all(p.done(c) for p in self.pops):
            solved += generation(ga, lat, self.pops, self.tests, self.obs, c)
            gens += 1
            if on_generation is not None:
                on_generation(self, gens)
        refine_rec = None
        if c.refine:
            from .refine import refine_population

            refine_rec = []
            for p in self.pops:
                r = refine_population(lat, p, self.tests, self.objective(), c,
                                      iterations=c.refine)
                solved += r["solved"]
                refine_rec.append(r)
        k, rest, fit = self.best()
        i = self.pops[k].best_index()
        near = _nearest(self.tests, self.heldout.tests)
        oe = objective_error(lat, rest, self.heldout, max_iter=c.heldout_max_iter,
                             tol=c.heldout_tol, start=self.pops[k].positions[i, near],
                             kind=c.objective)
        self.evaluations += solved
        rec = {"n_tests": self.n_tests, "test": test.round(12).tolist(), **how,
               "error": oe["error"], "heldout_mean": oe["mean"],
               "error_normalised": oe["error_normalised"], "error_paper": oe["error_paper"],
               "reaction_rms": oe["reaction_rms"],
               "location_rms": oe["location_rms"], "heldout_converged": oe["converged"],
               "best_fitness": [float(p.fitness.max()) for p in self.pops],
               "best_population": k, "generations": [int(p.generations) for p in self.pops],
               "networks_solved": int(solved), "seconds": time.perf_counter() - t0,
               "best_rest": rest.tolist()}
        if refine_rec is not None:
            rec["refine"] = refine_rec
        self.records.append(rec)
        return rec

    def as_arm(self, arm: str) -> "EEARun":
        """This run's state as the other arm's (valid after the first cycle only,
        which does not depend on the arm: the shared first test)."""
        if self.n_tests > 1:
            raise ValueError("only the first cycle is shared by the arms")
        meta, arrays = self.state_dict()
        meta["arm"] = arm
        return EEARun.from_state_dict(self.target, self.lattice, self.heldout, meta, arrays)

    def spread(self) -> dict:
        """`spread_of_tests` of this run's tests."""
        return spread_of_tests(self.target, self.tests, self.config.test_space)

    # ---- checkpoints ------------------------------------------------------
    def state_dict(self) -> tuple[dict, dict]:
        """(meta, arrays) for `ti_tendon.checkpoint.save_checkpoint`: JSON-able
        meta (config, RNG states, records) and numpy arrays (tests,
        observations, populations)."""
        meta = {"config": self.config.to_dict(), "arm": self.arm, "seed": self.seed,
                "run_index": self.run_index,
                "rngs": {k: rng_state(r) for k, r in self.rngs.items()},
                "records": self.records, "evaluations": self.evaluations, "pops": []}
        arrays = {"tests": self.tests, "obs.reaction": self.obs.reaction,
                  "obs.location": self.obs.location, "obs.displacement": self.obs.displacement}
        for k, p in enumerate(self.pops):
            pm, pa = p.state(f"pop{k}.")
            meta["pops"].append(pm)
            arrays.update(pa)
        return meta, arrays

    @classmethod
    def from_state_dict(cls, target, lattice, heldout, meta, arrays) -> "EEARun":
        pops = [Population.from_state(f"pop{k}.", pm, arrays)
                for k, pm in enumerate(meta["pops"])]
        obs = Observation(np.array(arrays["obs.reaction"]), np.array(arrays["obs.location"]),
                          np.array(arrays["obs.displacement"]))
        return cls(target, lattice, EEAConfig.from_dict(meta["config"]), meta["arm"],
                   int(meta["seed"]), int(meta["run_index"]), heldout,
                   {k: rng_from_state(s) for k, s in meta["rngs"].items()}, pops,
                   np.array(arrays["tests"]), obs, [dict(r) for r in meta["records"]],
                   int(meta["evaluations"]))

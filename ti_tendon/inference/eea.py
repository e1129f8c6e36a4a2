"""Estimation–exploration inference (paper §II-E, Fig. 11): two coevolving model
populations and tests chosen to make their best models disagree.

One *cycle* of a run (`EEARun.cycle`):

1. a test is performed on the target — the first one random; after that, in
   the ``intelligent`` arm, the candidate test (of ``candidates`` random ones,
   drawn within the target's declared ranges) on which the best models of the
   two populations disagree most (`choose_test`), in the ``random`` arm a
   random one;
2. both populations restart from their best model plus ``population − 1`` new
   random ones (`restart`; the first cycle starts from random populations) and
   every model is evaluated on all the data so far;
3. each population evolves by deterministic crowding until its best fitness
   has not improved (by more than ``stagnation_tol``) for ``stagnation``
   generations (or after ``max_generations``): both populations' children go
   in one batched solve per stage (see *Staged evaluation*);
4. the objective error of the best model of the two (`objective_error`) is
   measured on ``heldout`` random tests the algorithm never sees.

Data of a test.  The paper's tests return the reaction forces at the grounded
nodes *and* the locations of the input nodes, so the fitness here uses both.
With d_p = (F_p / s_F, w · u_p / s_u) — the reactions at all grounded nodes and
the displacements of all input nodes from rest (the lattice's input nodes start
at the target's, so a location error is a displacement error), stacked, each
block divided by its norm in the first test (s_F, s_u: N and mm made
commensurate, fixed for the run) and ``w`` = ``location_weight`` —

    ε_p = ‖d'_p − d_p‖ / ‖d_p‖

plus the penalty of `ti_tendon.inference.fitness` for a solve stopped at
``max_iter`` (relative residual); ε = ½ mean_p ε_p + ½ max_p ε_p and fitness =
1 − ε as there.  (The planar GA's per-node sum Σ_i |ΔF_i| / |F_i| blows up
where a grounded node or an input barely moves or carries little, and the
intelligent tests go exactly there; the stacked form does not, and it is the
objective error's form.)

Variation.  Parents are paired at random; a pair makes two children by
*Gaussian crossover* with probability ``crossover_rate`` (per link
``child_a = a + w (b − a)``, ``child_b = b + w' (a − b)``, w, w' ~ N(0,
``crossover_sigma``²) independently per link and child), else copies; then each
child is mutated with probability ``mutation_rate`` (`ga.mutate`: a normal
step on ~``mutation_links`` links).  Rest lengths are clamped to ``clamp`` ×
span.  Each child competes with the parent it is closer to (`ga.crowding_pairing`)
and replaces it when at least as fit (`ga.crowding_replace`); a child that is an
exact copy is not solved (it would change nothing).

Staged evaluation (exact, ``staged=True``).  A child only matters if it beats
the parent it competes with, and ε_p ≥ 0, so after solving a child on a subset
S of the T tests ε ≥ ½ max_S ε_p + ½ Σ_S ε_p / T.  Children are solved first on
their rival's worst test, then on the next 2, 4, ... worst; a child whose bound
already exceeds its rival's ε is dropped.  Survivors are solved on every test,
so selection is exactly that of full evaluation (a test checks this), at a
fraction of the solves.

Disagreement of two models on a test (`disagreement`): their predicted reactions
and input-node locations stacked into one vector, each block divided by the
target's RMS magnitude over the tests so far (N and mm made commensurate),
``‖d_A − d_B‖ / ½(‖d_A‖ + ‖d_B‖)`` with d = (F / s_F, u / s_u) — a relative
disagreement, like the objective error.  Candidates on which either model has
not converged rank below all others.

Choosing the test (`choose_test`).  ``candidate_mode="exact"`` solves every
candidate on both models in one batched solve (4000 lattices: seconds on a
2-core CPU).  ``"linear"`` (the default) predicts every candidate's response
from each model's equilibria under the tests so far (`tangent_response`: the
tangent stiffness of the taut links at the nearest test's equilibrium, one
linear step), then solves only the ``candidate_verify`` most promising
candidates exactly (one batched solve, warm-started from the prediction) and
takes the largest solved disagreement; ``candidate_audit`` also runs the exact
mode and records where the fast pick ranks.

Objective error of a model (`objective_error`): the maximum over the held-out
tests of ``‖d_model − d_target‖ / ‖d_target‖`` with the same stacking, the
scales s_F, s_u being the target's RMS |F| and |u| over the held-out tests
(‖·‖ over all grounded and input nodes).

Everything random comes from ``numpy`` Generators whose states are part of
`EEARun.state_dict`, so a run is reproducible by seed and resumes bit for bit.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .fitness import REACTION_FLOOR, fitness_from_errors, total_error
from .ga import crowding_pairing, crowding_replace, genome_distance, init_population, mutate
from .lattice import Lattice
from .targets import Target

ARMS = ("intelligent", "random")


@dataclass
class EEAConfig:
    """Parameters of estimation–exploration; the defaults are the paper's where it
    gives them (populations of 60, 95 % crossover, 5 % mutation, stagnation
    150 generations, 2000 candidate tests, 100 held-out tests) and ours
    otherwise."""

    population: int = 60              # per population (even)
    n_populations: int = 2
    crossover_rate: float = 0.95
    crossover_sigma: float = 0.05     # SD of the per-link Gaussian crossover weight (0.5
                                      # makes children of a good model and a random one
                                      # hopeless; 0.02–0.05 searched best on winslow)
    mutation_rate: float = 0.05       # probability that a child is mutated
    mutation_links: float = 2.0       # expected links changed by a mutation (≥ 1)
    mutation_sigma: float = 0.005     # mutation step SD, × span
    init_range: tuple = (0.98, 1.10)  # random rest lengths, × span (the planar GA's
                                      # (0.97, 1.15) starts further off on winslow)
    clamp: tuple = (0.90, 1.50)       # allowed rest lengths, × span
    stagnation: int = 150             # generations without improvement → next test
    stagnation_tol: float = 2e-4      # an improvement of the best fitness must exceed this
                                      # (≈ the fitness noise of solves to `tol`)
    max_generations: int = 3000       # cap per cycle (a safety net, not the paper's)
    candidates: int = 2000            # candidate tests per intelligent choice
    heldout: int = 100                # held-out tests of the objective error
    location_weight: float = 1.0      # weight of input-location errors in ε_p
    staged: bool = True               # exact early rejection of hopeless children
    max_iter: int = 400               # relaxation sweeps per (child, test) solve (then the
                                      # residual is charged to ε_p, see fitness.py)
    tol: float = 1e-3                 # solver tolerance (relative to the test's largest force)
    candidate_mode: str = "linear"    # "linear": tangent screening + exact check (see
                                      # choose_test); "exact": every candidate solved
    candidate_verify: int = 16        # candidates solved exactly in linear mode
    candidate_warm: str = "linear"    # warm start of candidate solves: "nearest" | "linear"
    candidate_max_iter: int = 600     # relaxation sweeps per candidate solve
    candidate_tol: float = 1e-3
    candidate_audit: bool = False     # linear mode: also solve every candidate, record agreement
    heldout_max_iter: int = 20000     # ... for the objective error
    heldout_tol: float = 1e-6

    def __post_init__(self):
        if self.population < 2 or self.population % 2:
            raise ValueError("population must be an even number ≥ 2")
        if self.n_populations < 1:
            raise ValueError("n_populations must be ≥ 1")
        for name in ("crossover_rate", "mutation_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]")
        if self.stagnation < 1 or self.max_generations < 1:
            raise ValueError("stagnation and max_generations must be ≥ 1")
        if self.candidate_mode not in ("exact", "linear"):
            raise ValueError("candidate_mode must be 'exact' or 'linear'")
        if self.candidate_warm not in ("nearest", "linear"):
            raise ValueError("candidate_warm must be 'nearest' or 'linear'")
        if self.candidates < 1 or self.heldout < 1:
            raise ValueError("candidates and heldout must be ≥ 1")
        self.init_range = tuple(float(v) for v in self.init_range)
        self.clamp = tuple(float(v) for v in self.clamp)
        if not 0 < self.clamp[0] <= self.init_range[0] <= self.init_range[1] <= self.clamp[1]:
            raise ValueError("need 0 < clamp[0] <= init_range[0] <= init_range[1] <= clamp[1]")

    def to_dict(self) -> dict:
        return json_ready(dataclasses.asdict(self))


def json_ready(obj):
    """Tuples → lists (so a config survives a JSON round trip unchanged)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    return obj


# ---- the target's data -----------------------------------------------------------
@dataclass
class Observation:
    """What a test returns: reactions at the grounded nodes (T, G, 3), N, and
    input-node locations (T, n_inputs, 3), mm, with their displacements from
    rest (T, n_inputs, 3)."""

    reaction: np.ndarray
    location: np.ndarray
    displacement: np.ndarray

    @classmethod
    def empty(cls, n_grounded: int, n_inputs: int) -> "Observation":
        return cls(np.zeros((0, n_grounded, 3)), np.zeros((0, n_inputs, 3)),
                   np.zeros((0, n_inputs, 3)))

    def __len__(self) -> int:
        return self.reaction.shape[0]

    def append(self, other: "Observation") -> "Observation":
        return Observation(*(np.concatenate([a, b]) for a, b in
                             zip(self.arrays(), other.arrays())))

    def arrays(self):
        return (self.reaction, self.location, self.displacement)

    def scales(self) -> tuple[float, float]:
        """(s_F, s_u): RMS over tests of ‖reactions‖ and of ‖input displacements‖."""
        return (_rms_norm(self.reaction), _rms_norm(self.displacement))

    def fitness_scales(self) -> tuple[float, float]:
        """(s_F, s_u) of the fitness: ‖reactions‖ and ‖input displacements‖ of the
        first test (fixed for a run, so stored errors stay valid as tests come)."""
        return (_rms_norm(self.reaction[:1]), _rms_norm(self.displacement[:1]))


def _rms_norm(a) -> float:
    a = np.asarray(a, float)
    if a.shape[0] == 0:
        return 1.0
    v = float(np.sqrt(np.mean(np.sum(a.reshape(a.shape[0], -1) ** 2, axis=1))))
    return max(v, REACTION_FLOOR)


def observe(target: Target, tests) -> Observation:
    """Run tests (T, n_inputs, 3) on the hidden network (full precision): the
    reactions and input-node locations.  Raises `ModelError` like
    `Target.observe` when the target does not reach equilibrium."""
    from ..model import ModelError

    tests = np.asarray(tests, float).reshape(-1, target.n_inputs, 3)
    reac = target.observe(tests)             # checks convergence and non-zero reactions
    res = target.solve(tests)
    if not res.converged.all():              # (observe would have raised already)
        raise ModelError("the target does not reach equilibrium under a test", target.source)
    loc = res.positions[:, target.input_index]
    disp = loc - target.model.positions[target.input_index][None]
    return Observation(reac, loc, disp)


# ---- solving (model, test) pairs ---------------------------------------------------
@dataclass
class Pairs:
    """Solves of B (genome, test) pairs."""

    reaction: np.ndarray        # (B, G, 3)
    location: np.ndarray        # (B, n_inputs, 3)
    positions: np.ndarray       # (B, N, 3)
    converged: np.ndarray       # (B,)
    residual: np.ndarray        # (B,) N
    iterations: np.ndarray      # (B,)
    peak: np.ndarray            # (B,) largest input force of the test, N


def solve_pairs(lattice: Lattice, rest, tests, start=None, *, max_iter: int, tol: float) -> Pairs:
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
        return Pairs(z((0, G, 3)), z((0, I, 3)), z((0, N, 3)), z(0, bool), z(0), z(0, int), z(0))
    kw = dict(rest_length=rest, loads=lattice.loads(tests), max_iter=max_iter, tol=tol)
    if start is not None:
        kw["state"] = State.at(np.asarray(start, float).reshape(B, N, 3))
    res = solve(lattice.model, **kw)
    pos = res.positions
    return Pairs(res.reaction[:, lattice.grounded_index], pos[:, lattice.input_index], pos,
                 res.converged.copy(), res.residual.copy(), res.iterations.copy(),
                 np.linalg.norm(tests, axis=2).max(axis=1))


def pair_errors(pairs: Pairs, obs: Observation, test_index, location_weight: float,
                rest_location=None) -> np.ndarray:
    """ε_p (B,) of solved pairs against the observation of test ``test_index[b]``:
    ``‖d' − d‖ / ‖d‖`` with d = (reactions / s_F, w · input displacements / s_u)
    (`Observation.fitness_scales`; ``w`` = ``location_weight``), plus the
    non-convergence penalty.  ``rest_location`` (n_inputs, 3): the model's input
    nodes at rest (default: the target's)."""
    t = np.asarray(test_index, int)
    if len(t) == 0:
        return np.zeros(0)
    sF, su = obs.fitness_scales()
    x0 = obs.location[0] - obs.displacement[0] if rest_location is None else rest_location
    B = len(t)
    blocks_m = [pairs.reaction.reshape(B, -1) / sF]
    blocks_o = [obs.reaction[t].reshape(B, -1) / sF]
    if location_weight:
        w = float(location_weight) / su
        blocks_m.append(w * (pairs.location - x0[None]).reshape(B, -1))
        blocks_o.append(w * obs.displacement[t].reshape(B, -1))
    dm, do = np.concatenate(blocks_m, axis=1), np.concatenate(blocks_o, axis=1)
    eps = np.linalg.norm(dm - do, axis=1) / np.maximum(np.linalg.norm(do, axis=1),
                                                       REACTION_FLOOR)
    pen = np.where(pairs.converged, 0.0, pairs.residual / np.maximum(pairs.peak, REACTION_FLOOR))
    return eps + pen


def _x0(lattice: Lattice) -> np.ndarray:
    """The lattice's input nodes at rest (n_inputs, 3)."""
    return lattice.model.positions[lattice.input_index]


# ---- a population ---------------------------------------------------------------
@dataclass
class Population:
    """Genomes and their data on every test so far (P individuals, T tests)."""

    rest: np.ndarray            # (P, L)
    eps: np.ndarray             # (P, T)
    positions: np.ndarray       # (P, T, N, 3) equilibria (warm starts)
    reaction: np.ndarray        # (P, T, G, 3)
    location: np.ndarray        # (P, T, n_inputs, 3)
    converged: np.ndarray       # (P, T)
    stagnant: int = 0
    generations: int = 0        # in the current cycle
    best_reference: float = -np.inf

    FIELDS = ("rest", "eps", "positions", "reaction", "location", "converged")

    @property
    def fitness(self) -> np.ndarray:
        return fitness_from_errors(self.eps)

    def best_index(self) -> int:
        return int(np.argmax(self.fitness))

    def best(self) -> tuple[np.ndarray, float]:
        i = self.best_index()
        return self.rest[i].copy(), float(self.fitness[i])

    def done(self, config: EEAConfig) -> bool:
        return self.stagnant >= config.stagnation or self.generations >= config.max_generations


def evaluate_population(lattice: Lattice, rest, tests, obs: Observation, config: EEAConfig,
                        start=None) -> tuple[Population, int]:
    """A `Population` of genomes (P, L) on all tests (one batched solve);
    ``start`` (P, T, N, 3) warm starts or None.  Returns it and the number of
    networks solved."""
    rest = np.asarray(rest, float)
    P, T = rest.shape[0], len(tests)
    pi, ti = np.repeat(np.arange(P), T), np.tile(np.arange(T), P)
    st = None if start is None else np.asarray(start).reshape(P * T, lattice.n_nodes, 3)
    pr = solve_pairs(lattice, rest[pi], np.asarray(tests)[ti], st, max_iter=config.max_iter,
                     tol=config.tol)
    eps = pair_errors(pr, obs, ti, config.location_weight, _x0(lattice))
    shape = (P, T)
    pop = Population(rest.copy(), eps.reshape(shape), pr.positions.reshape(shape + (-1, 3)),
                     pr.reaction.reshape(shape + (-1, 3)), pr.location.reshape(shape + (-1, 3)),
                     pr.converged.reshape(shape))
    return pop, P * T


def add_test(lattice: Lattice, pop: Population, tests, obs: Observation,
             config: EEAConfig) -> int:
    """Evaluate a population on the newest test (the last of ``tests``), warm
    started from each individual's equilibrium under its nearest earlier test;
    appends to its data in place.  Returns the number of networks solved."""
    tests = np.asarray(tests, float)
    T = len(tests)
    P = pop.rest.shape[0]
    if T > 1:
        near = _nearest(tests[:-1], tests[-1:])[0]
        start = pop.positions[:, near]
    else:
        start = None
    pr = solve_pairs(lattice, pop.rest, np.repeat(tests[-1:], P, axis=0), start,
                     max_iter=config.max_iter, tol=config.tol)
    eps = pair_errors(pr, obs, np.full(P, T - 1), config.location_weight,
                      _x0(lattice))
    pop.eps = np.concatenate([pop.eps, eps[:, None]], axis=1)
    pop.positions = np.concatenate([pop.positions, pr.positions[:, None]], axis=1)
    pop.reaction = np.concatenate([pop.reaction, pr.reaction[:, None]], axis=1)
    pop.location = np.concatenate([pop.location, pr.location[:, None]], axis=1)
    pop.converged = np.concatenate([pop.converged, pr.converged[:, None]], axis=1)
    return P


def _nearest(reference, query) -> np.ndarray:
    """Index into ``reference`` (R, n, 3) of the nearest test to each query (Q, n, 3)."""
    r = np.asarray(reference, float).reshape(len(reference), -1)
    q = np.asarray(query, float).reshape(len(query), -1)
    d = ((q[:, None] - r[None]) ** 2).sum(axis=2)
    return d.argmin(axis=1)


def restart(rng: np.random.Generator, lattice: Lattice, pop: Population, tests,
            obs: Observation, config: EEAConfig) -> tuple[Population, int]:
    """The population's best model (its data on the newest test added) plus
    ``population − 1`` new random models evaluated on all tests (cold).  The
    best model is row 0.  Returns the new population and the networks solved."""
    tests = np.asarray(tests, float)
    i = pop.best_index()
    keep = Population(*(getattr(pop, f)[i:i + 1].copy() for f in Population.FIELDS))
    solved = 0
    if keep.eps.shape[1] < len(tests):
        solved += add_test(lattice, keep, tests, obs, config)
    fresh = init_population(rng, lattice, config.population - 1, config.init_range)
    new, n = evaluate_population(lattice, fresh, tests, obs, config)
    solved += n
    out = Population(*(np.concatenate([getattr(keep, f), getattr(new, f)])
                       for f in Population.FIELDS))
    out.best_reference = float(out.fitness.max())
    return out, solved


# ---- variation --------------------------------------------------------------------
def gaussian_crossover(rng: np.random.Generator, a, b, lattice: Lattice, sigma: float = 0.5,
                       clamp=(0.9, 1.5)) -> tuple[np.ndarray, np.ndarray]:
    """Children of parent pairs a, b (n, L): ``a + w (b − a)`` and ``b + w' (a − b)``
    with w, w' ~ N(0, sigma²) per link, clamped to ``clamp`` × span."""
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    w = rng.normal(0.0, sigma, size=(2,) + a.shape)
    lo, hi = clamp[0] * lattice.span, clamp[1] * lattice.span
    ca = np.clip(a + w[0] * (b - a), lo, hi)
    cb = np.clip(b + w[1] * (a - b), lo, hi)
    return ca, cb


def make_children(rng: np.random.Generator, pop: Population, lattice: Lattice,
                  config: EEAConfig):
    """One generation's children of a population.

    Returns (kids (P, L), base (P,) parent each kid was made from (its warm
    start), rival (P,) parent it competes with, changed (P,) bool)."""
    P = pop.rest.shape[0]
    h = P // 2
    order = rng.permutation(P)
    pa, pb = order[0::2], order[1::2]
    A, B = pop.rest[pa], pop.rest[pb]
    do_x = rng.random(h) < config.crossover_rate
    xa, xb = gaussian_crossover(rng, A, B, lattice, config.crossover_sigma, config.clamp)
    ka = np.where(do_x[:, None], xa, A)
    kb = np.where(do_x[:, None], xb, B)
    kids = np.concatenate([ka, kb])
    do_m = rng.random(P) < config.mutation_rate
    mutated = mutate(rng, kids, lattice, links=config.mutation_links,
                     sigma=config.mutation_sigma, clamp=config.clamp)
    kids = np.where(do_m[:, None], mutated, kids)
    base = np.concatenate([pa, pb])
    changed = np.any(kids != pop.rest[base], axis=1)
    d = lambda x, y: genome_distance(x, y, lattice)
    straight = crowding_pairing(d(A, kids[:h]), d(B, kids[h:]), d(A, kids[h:]), d(B, kids[:h]))
    rival = np.concatenate([np.where(straight, pa, pb), np.where(straight, pb, pa)])
    return kids, base, rival, changed


def stage_bounds(T: int) -> list[tuple[int, int]]:
    """Test-rank ranges of the staged evaluation: [0,1), [1,3), [3,7), ... up to T."""
    out, lo, size = [], 0, 1
    while lo < T:
        hi = min(T, lo + size)
        out.append((lo, hi))
        lo, size = hi, size * 2
    return out


def generation(rng: np.random.Generator, lattice: Lattice, pops: list, tests,
               obs: Observation, config: EEAConfig) -> int:
    """One generation of deterministic crowding for every population that is not
    done, all children solved together (staged, see the module docstring).
    Updates the populations in place; returns the number of networks solved."""
    tests = np.asarray(tests, float)
    T = len(tests)
    active = [k for k, p in enumerate(pops) if not p.done(config)]
    jobs = []                        # per active population: kids, base, rival, changed
    for k in active:
        jobs.append(make_children(rng, pops[k], lattice, config))
    # flat list of evaluated children: (population slot j, child c)
    slots, childs = [], []
    for j, (kids, base, rival, changed) in enumerate(jobs):
        idx = np.nonzero(changed)[0]
        slots.append(np.full(len(idx), j))
        childs.append(idx)
    slots = np.concatenate(slots) if slots else np.zeros(0, int)
    childs = np.concatenate(childs) if childs else np.zeros(0, int)
    K = len(childs)
    rival_eps = np.array([total_error(pops[active[j]].eps[jobs[j][2][c]])
                          for j, c in zip(slots, childs)]) if K else np.zeros(0)
    # tests in order of the rival's ε_p, worst first
    order = np.array([np.argsort(-pops[active[j]].eps[jobs[j][2][c]], kind="stable")
                      for j, c in zip(slots, childs)]).reshape(K, T)
    eps = np.full((K, T), np.nan)
    N = lattice.n_nodes
    G, I = len(lattice.grounded_index), len(lattice.input_index)
    positions = np.zeros((K, T, N, 3))
    reaction = np.zeros((K, T, G, 3))
    location = np.zeros((K, T, I, 3))
    converged = np.zeros((K, T), bool)
    alive = np.ones(K, bool)
    solved = 0
    ranges = stage_bounds(T) if config.staged else [(0, T)]
    for lo, hi in ranges:
        ci = np.nonzero(alive)[0]
        if len(ci) == 0:
            break
        cc = np.repeat(ci, hi - lo)
        tt = order[ci, lo:hi].reshape(-1)
        rest = np.array([jobs[slots[c]][0][childs[c]] for c in cc]).reshape(-1, lattice.n_links)
        start = np.array([pops[active[slots[c]]].positions[jobs[slots[c]][1][childs[c]], t]
                          for c, t in zip(cc, tt)]).reshape(-1, N, 3)
        pr = solve_pairs(lattice, rest, tests[tt], start, max_iter=config.max_iter,
                         tol=config.tol)
        solved += len(cc)
        e = pair_errors(pr, obs, tt, config.location_weight, _x0(lattice))
        eps[cc, tt] = e
        positions[cc, tt] = pr.positions
        reaction[cc, tt] = pr.reaction
        location[cc, tt] = pr.location
        converged[cc, tt] = pr.converged
        if hi < T:
            done_e = np.where(np.isnan(eps[ci]), 0.0, eps[ci])
            bound = 0.5 * done_e.max(axis=1) + 0.5 * done_e.sum(axis=1) / T
            # a child is dropped only when certainly worse (margin for rounding)
            hopeless = bound > rival_eps[ci] * (1 + 1e-12) + 1e-15
            alive[ci[hopeless]] = False
    # replacement
    for j, k in enumerate(active):
        pop = pops[k]
        kids, base, rival, changed = jobs[j]
        mine = np.nonzero((slots == j) & alive)[0]
        if len(mine):
            c = childs[mine]
            r = rival[c]
            win = crowding_replace(pop.fitness[r], fitness_from_errors(eps[mine]))
            # a parent can be the rival of only one child: slots are disjoint
            w, rw = mine[win], r[win]
            pop.rest[rw] = kids[childs[w]]
            pop.eps[rw] = eps[w]
            pop.positions[rw] = positions[w]
            pop.reaction[rw] = reaction[w]
            pop.location[rw] = location[w]
            pop.converged[rw] = converged[w]
        pop.generations += 1
        best = float(pop.fitness.max())
        if best > pop.best_reference + config.stagnation_tol:
            pop.best_reference = best
            pop.stagnant = 0
        else:
            pop.stagnant += 1
    return solved


# ---- tests -----------------------------------------------------------------------
def disagreement(pred_a, pred_b, scales) -> np.ndarray:
    """Relative disagreement of two models' predictions on C tests.

    ``pred_*`` = (reactions (C, G, 3), displacements or locations (C, n_inputs,
    3)); ``scales`` = (s_F, s_u).  Returns (C,) ``‖d_A − d_B‖ / ½(‖d_A‖ + ‖d_B‖)``
    with d the reactions / s_F and displacements / s_u stacked (differences of
    locations are differences of displacements)."""
    da, db = _stack(pred_a, scales), _stack(pred_b, scales)
    num = np.linalg.norm(da - db, axis=1)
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


def tangent_stiffness(lattice: Lattice, rest, positions) -> np.ndarray:
    """In-plane tangent stiffness (U, 2N, 2N) of genome ``rest`` (L,) at
    positions (U, N, 3): taut links contribute ``EA/L0 n nᵀ + T/L (I − n nᵀ)``
    (DOF 2·node + axis)."""
    m = lattice.model
    rest = np.asarray(rest, float)
    x = np.asarray(positions, float)[..., :2]
    U, N = x.shape[0], x.shape[1]
    ends, EA = m.ends, m.stiffness
    d = x[:, ends[:, 1]] - x[:, ends[:, 0]]                       # (U, E, 2)
    L = np.linalg.norm(d, axis=2)
    n = d / np.maximum(L, 1e-300)[..., None]
    taut = L > rest
    k_ax = np.where(taut, EA / rest, 0.0)
    kg = np.where(taut, EA * (L - rest) / rest / np.maximum(L, 1e-300), 0.0)
    nn = n[..., :, None] * n[..., None, :]
    ke = k_ax[..., None, None] * nn + kg[..., None, None] * (np.eye(2) - nn)   # (U, E, 2, 2)
    i, j = ends[:, 0], ends[:, 1]
    r = np.arange(2)
    rows = lambda a: (2 * a[:, None, None] + r[None, :, None])
    cols = lambda b: (2 * b[:, None, None] + r[None, None, :])
    flat = np.concatenate([(rows(a) * 2 * N + cols(b)).reshape(len(ends), 4)
                           for a, b in ((i, i), (j, j), (i, j), (j, i))], axis=1)   # (E, 16)
    w = np.concatenate([ke.reshape(U, -1, 4)] * 2 + [-ke.reshape(U, -1, 4)] * 2, axis=2)
    off = (np.arange(U) * (2 * N) ** 2)[:, None, None]
    K = np.bincount((flat[None] + off).ravel(), weights=w.ravel(), minlength=U * (2 * N) ** 2)
    return K.reshape(U, 2 * N, 2 * N)


def tangent_response(lattice: Lattice, rest, positions, reactions, tests, queries, near):
    """Linear prediction of a model's response to query tests.

    The model (genome ``rest`` (L,)) is in equilibrium at ``positions`` (T, N, 3)
    with ``reactions`` (T, G, 3) under ``tests`` (T, n_inputs, 3).  Query c
    (C, n_inputs, 3) is predicted from its anchor ``near[c]`` by the tangent
    stiffness there (`tangent_stiffness`, in-plane): δx = K_ff⁺ δf, δR = K_gf δx
    (K_ff⁺: pseudo-inverse, so mechanisms do not move).  Exact to first order
    while no link changes between slack and taut.  Returns (reactions (C, G,
    3), positions (C, N, 3))."""
    m = lattice.model
    pos = np.asarray(positions, float)
    free = np.nonzero(~m.fixed)[0]
    grounded = lattice.grounded_index
    fdof = (2 * free[:, None] + np.arange(2)).ravel()
    gdof = (2 * grounded[:, None] + np.arange(2)).ravel()
    slot = {nd: k for k, nd in enumerate(free)}
    in_slot = np.array([slot[nd] for nd in lattice.input_index])
    queries = np.asarray(queries, float)
    tests = np.asarray(tests, float)
    near = np.asarray(near, int)
    C = queries.shape[0]
    used, inv = np.unique(near, return_inverse=True)
    K = tangent_stiffness(lattice, rest, pos[used])
    Kff = K[:, fdof][:, :, fdof]
    Kgf = K[:, gdof][:, :, fdof]
    Ainv = np.linalg.pinv(Kff, rcond=1e-10, hermitian=True)       # (U, F, F)
    df = np.zeros((C, len(free), 2))
    df[:, in_slot] = queries[:, :, :2] - tests[near][:, :, :2]
    df = df.reshape(C, -1)
    dx = np.einsum("cij,cj->ci", Ainv[inv], df)
    dr = np.einsum("cij,cj->ci", Kgf[inv], dx)
    xs = pos[near].copy()
    xs[:, free, :2] += dx.reshape(C, -1, 2)
    rs = np.asarray(reactions, float)[near].copy()
    rs[:, :, :2] += dr.reshape(C, -1, 2)
    return rs, xs


def choose_test(lattice: Lattice, models, candidates, scales, *, anchors=None,
                mode: str = "exact", verify: int = 16, warm: str = "nearest",
                max_iter: int = 600, tol: float = 1e-3) -> Choice:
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
                               (pred[1][0], pred[1][1][:, inp] - x0), scales)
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
    dis_s = disagreement(a, b, scales)
    ok_s = pr.converged[:S] & pr.converged[S:]
    dis = dis_lin.copy() if mode == "linear" else np.zeros(C)
    ok = np.zeros(C, bool)
    dis[solve_idx], ok[solve_idx] = dis_s, ok_s
    k = int(solve_idx[pick_candidate(dis_s, ok_s)])
    return Choice(k, cand[k].copy(), dis, ok, time.perf_counter() - t0, int(pr.iterations.sum()))


# ---- objective error --------------------------------------------------------------
@dataclass
class Heldout:
    """Held-out tests and the target's responses to them."""

    tests: np.ndarray           # (H, n_inputs, 3)
    obs: Observation

    @property
    def scales(self):
        return self.obs.scales()


def objective_from(reaction, displacement, heldout: Heldout) -> np.ndarray:
    """Per held-out test ``‖d_model − d_target‖ / ‖d_target‖`` (H,) from a model's
    reactions (H, G, 3) and input displacements (H, n_inputs, 3)."""
    s = heldout.scales
    dm = _stack((reaction, displacement), s)
    dt = _stack((heldout.obs.reaction, heldout.obs.displacement), s)
    return np.linalg.norm(dm - dt, axis=1) / np.maximum(np.linalg.norm(dt, axis=1),
                                                         REACTION_FLOOR)


def objective_error(lattice: Lattice, rest, heldout: Heldout, *, max_iter: int = 20000,
                    tol: float = 1e-6, start=None) -> dict:
    """Objective error of a model (L,) on held-out tests: max over tests of
    ``‖d_model − d_target‖ / ‖d_target‖`` (see the module docstring).  Returns
    {"error", "mean" (over tests), "per_test" (H,), "converged" (count),
    "reaction_rms", "location_rms"}
    (the last two: RMS over tests of the relative reaction and input-location
    errors alone)."""
    H = len(heldout.tests)
    rest = np.asarray(rest, float).reshape(1, -1)
    pr = solve_pairs(lattice, np.repeat(rest, H, axis=0), heldout.tests, start,
                     max_iter=max_iter, tol=tol)
    x0 = _x0(lattice)[None]
    per = objective_from(pr.reaction, pr.location - x0, heldout)
    rel = lambda m, t: np.linalg.norm((m - t).reshape(H, -1), axis=1) / np.maximum(
        np.linalg.norm(t.reshape(H, -1), axis=1), REACTION_FLOOR)
    rf = rel(pr.reaction, heldout.obs.reaction)
    ru = rel(pr.location - x0, heldout.obs.displacement)
    return {"error": float(per.max()), "mean": float(per.mean()), "per_test": per,
            "converged": int(pr.converged.sum()),
            "reaction_rms": float(np.sqrt(np.mean(rf ** 2))),
            "location_rms": float(np.sqrt(np.mean(ru ** 2)))}


# ---- a run ------------------------------------------------------------------------
def run_seeds(seed: int, run_index: int) -> dict:
    """The random streams of run ``run_index`` (shared by both arms: the same
    starting populations and first test, so the arms are paired)."""
    ss = lambda *key: np.random.SeedSequence(int(seed), spawn_key=(1, int(run_index)) + key)
    return {"ga": ss(0), "first": ss(1), "random_tests": ss(2), "candidates": ss(3)}


def heldout_seed(seed: int) -> np.random.SeedSequence:
    """The held-out tests' stream (the same for every run and arm)."""
    return np.random.SeedSequence(int(seed), spawn_key=(0,))


def make_heldout(target: Target, seed: int, n: int) -> Heldout:
    tests = target.random_tests(np.random.default_rng(heldout_seed(seed)), n)
    return Heldout(tests, observe(target, tests))


def _rng_state(rng):
    return rng.bit_generator.state


def _rng_from(state):
    rng = np.random.Generator(getattr(np.random, state["bit_generator"])())
    rng.bit_generator.state = state
    return rng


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
        if arm not in ARMS:
            raise ValueError(f"arm must be one of {ARMS}")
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

    def next_test(self) -> tuple[np.ndarray, dict]:
        """The next test to perform and a record of how it was chosen."""
        t = self.target
        if self.n_tests == 0:
            return t.random_test(self.rngs["first"]), {"how": "random (first)"}
        if self.arm == "random":
            return t.random_test(self.rngs["random_tests"]), {"how": "random"}
        c = self.config
        cand = t.random_tests(self.rngs["candidates"], c.candidates)
        models, anchors = [], []
        for p in self.pops[:2]:
            i = p.best_index()
            models.append(p.rest[i])
            anchors.append((self.tests, p.positions[i], p.reaction[i]))
        if len(models) == 1:                  # a single population: nothing to compare
            return cand[0], {"how": "first candidate (one population)"}
        ch = choose_test(self.lattice, models, cand, self.obs.scales(), anchors=anchors,
                         mode=c.candidate_mode, verify=c.candidate_verify,
                         warm=c.candidate_warm, max_iter=c.candidate_max_iter,
                         tol=c.candidate_tol)
        how = {"how": "intelligent", "choice_seconds": ch.seconds,
               "disagreement": float(ch.disagreement[ch.index]),
               "disagreement_median": float(np.median(ch.disagreement)),
               "candidates_converged": int(ch.converged.sum()),
               "candidate_sweeps": ch.sweeps, "candidate_index": ch.index}
        if c.candidate_audit and c.candidate_mode != "exact":
            ex = choose_test(self.lattice, models, cand, self.obs.scales(), anchors=anchors,
                             mode="exact", warm=c.candidate_warm,
                             max_iter=c.candidate_max_iter, tol=c.candidate_tol)
            how["audit"] = {"exact_index": ex.index,
                            "exact_max": float(ex.disagreement[ex.index]),
                            "chosen_exact": float(ex.disagreement[ch.index]),
                            "chosen_rank": ex.rank_of(ch.index),
                            "exact_seconds": ex.seconds}
        return ch.test, how

    def cycle(self, on_generation=None) -> dict:
        """Perform the next test on the target, restart, evolve to stagnation and
        measure the objective error; returns (and appends) the cycle's record."""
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
                rest = init_population(ga, lat, c.population, c.init_range)
                p, n = evaluate_population(lat, rest, self.tests, self.obs, c)
                p.best_reference = float(p.fitness.max())
                self.pops.append(p)
                solved += n
        else:
            new = []
            for p in self.pops:
                q, n = restart(ga, lat, p, self.tests, self.obs, c)
                new.append(q)
                solved += n
            self.pops = new
        for p in self.pops:
            p.stagnant, p.generations = 0, 0
            p.best_reference = float(p.fitness.max())
        gens = 0
        while not all(p.done(c) for p in self.pops):
            solved += generation(ga, lat, self.pops, self.tests, self.obs, c)
            gens += 1
            if on_generation is not None:
                on_generation(self, gens)
        k, rest, fit = self.best()
        i = self.pops[k].best_index()
        near = _nearest(self.tests, self.heldout.tests)
        oe = objective_error(lat, rest, self.heldout, max_iter=c.heldout_max_iter,
                             tol=c.heldout_tol, start=self.pops[k].positions[i, near])
        self.evaluations += solved
        rec = {"n_tests": self.n_tests, "test": test.round(12).tolist(), **how,
               "error": oe["error"], "heldout_mean": oe["mean"],
               "reaction_rms": oe["reaction_rms"],
               "location_rms": oe["location_rms"], "heldout_converged": oe["converged"],
               "best_fitness": [float(p.fitness.max()) for p in self.pops],
               "best_population": k, "generations": [int(p.generations) for p in self.pops],
               "networks_solved": int(solved), "seconds": time.perf_counter() - t0,
               "best_rest": rest.tolist()}
        self.records.append(rec)
        return rec

    # ---- checkpoints ------------------------------------------------------
    def state_dict(self) -> tuple[dict, dict]:
        """(meta, arrays) for `ga.save_checkpoint`: JSON-able meta (config, RNG
        states, records) and numpy arrays (tests, observations, populations)."""
        meta = {"config": self.config.to_dict(), "arm": self.arm, "seed": self.seed,
                "run_index": self.run_index,
                "rngs": {k: _rng_state(r) for k, r in self.rngs.items()},
                "records": self.records, "evaluations": self.evaluations,
                "pops": [{"stagnant": p.stagnant, "generations": p.generations,
                          "best_reference": p.best_reference} for p in self.pops]}
        arrays = {"tests": self.tests, "obs.reaction": self.obs.reaction,
                  "obs.location": self.obs.location, "obs.displacement": self.obs.displacement}
        for k, p in enumerate(self.pops):
            for f in Population.FIELDS:
                arrays[f"pop{k}.{f}"] = getattr(p, f)
        return meta, arrays

    @classmethod
    def from_state_dict(cls, target, lattice, heldout, meta, arrays) -> "EEARun":
        cfg = meta["config"]
        config = EEAConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()})
        pops = []
        for k, pm in enumerate(meta["pops"]):
            p = Population(*(np.array(arrays[f"pop{k}.{f}"]) for f in Population.FIELDS))
            p.stagnant, p.generations = int(pm["stagnant"]), int(pm["generations"])
            p.best_reference = float(pm["best_reference"])
            pops.append(p)
        obs = Observation(np.array(arrays["obs.reaction"]), np.array(arrays["obs.location"]),
                          np.array(arrays["obs.displacement"]))
        return cls(target, lattice, config, meta["arm"], int(meta["seed"]),
                   int(meta["run_index"]), heldout,
                   {k: _rng_from(s) for k, s in meta["rngs"].items()}, pops,
                   np.array(arrays["tests"]), obs, list(meta["records"]),
                   int(meta["evaluations"]))

"""Settings of the two searches, declared once: `GAConfig` (the planar GA,
paper §II-B/§II-D) and `EEAConfig` (estimation–exploration, §II-E).

Both carry the same *variation* fields (`VARIATION_FIELDS`), which the operators
in `ti_tendon.inference.operators` read from whichever config they are given —
the operators have no defaults of their own, so an operator can no longer
disagree with the config that drives it (``mutate``'s old default step 0.01
against `GAConfig`'s 0.005; ``gaussian_crossover``'s 0.5 against `EEAConfig`'s
0.05).  The solver, stagnation, staging and refinement fields are shared too,
so `ti_tendon.inference.core` can run either search.

This module imports nothing from the package (so `targets` can validate a
target's ``ga`` table without importing the GA: no import cycle).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

VARIATION_FIELDS = ("crossover", "crossover_rate", "crossover_sigma", "mutation_rate",
                    "mutation_links", "mutation_sigma", "init_range", "clamp")


def json_ready(obj):
    """Tuples → lists (so a config survives a JSON round trip unchanged)."""
    if isinstance(obj, dict):
        return {k: json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    return obj


def _check_common(c) -> None:
    if c.population < 2 or c.population % 2:
        raise ValueError("population must be an even number ≥ 2")
    for name in ("crossover_rate", "mutation_rate"):
        v = getattr(c, name)
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{name} must be in [0, 1]")
    if c.crossover not in ("two-point", "gaussian"):
        raise ValueError("crossover must be 'two-point' or 'gaussian'")
    if c.mutation_sigma <= 0 or c.crossover_sigma <= 0 or c.mutation_links <= 0:
        raise ValueError("mutation_sigma, crossover_sigma and mutation_links must be > 0")
    if c.stagnation < 1 or c.max_generations < 1:
        raise ValueError("stagnation and max_generations must be ≥ 1")
    if c.refine < 0:
        raise ValueError("refine (Levenberg–Marquardt iterations) must be ≥ 0")
    c.init_range = tuple(float(v) for v in c.init_range)
    c.clamp = tuple(float(v) for v in c.clamp)
    if not 0 < c.clamp[0] <= c.init_range[0] <= c.init_range[1] <= c.clamp[1]:
        raise ValueError("need 0 < clamp[0] <= init_range[0] <= init_range[1] <= clamp[1]")


class _Config:
    def to_dict(self) -> dict:
        return json_ready(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, d: dict):
        """Inverse of `to_dict` (lists back to tuples; unknown keys are an error)."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass
class GAConfig(_Config):
    """Parameters of `PlanarGA` (defaults are those of the bundled studies)."""

    population: int = 16              # even
    init_range: tuple = (0.97, 1.15)  # initial rest length / span
    clamp: tuple = (0.90, 1.50)       # allowed rest length / span
    crossover: str = "two-point"      # the paper's §II-B.3 patch swap
    crossover_rate: float = 0.5
    crossover_sigma: float = 0.05     # (Gaussian crossover only; unused by two-point)
    mutation_rate: float = 1.0        # every child is mutated
    mutation_links: float = 2.0       # expected links mutated per child (at least 1)
    mutation_sigma: float = 0.005     # step SD, × span (0.5 % strain ≈ 0.5 N on a taut link)
    stagnation: int = 50              # generations without improvement → new test
    stagnation_tol: float = 2e-4      # an improvement must exceed this (≈ solver noise)
    max_generations: int = 150        # cap per test (bounds a run's time)
    max_iter: int = 400               # relaxation sweeps per solve (bounds a generation)
    tol: float = 1e-3                 # solver tolerance, relative to the test's largest force
    method: str = "auto"              # solver: Newton on lattices (ti_tendon.solve)
    staged: bool = False              # exact early rejection (same selection, fewer solves;
                                      # off by default so seeds give the runs they always gave)
    refine: int = 0                   # Levenberg–Marquardt iterations on the best model
                                      # after each test's evolution (0: off; see refine.py)

    def __post_init__(self):
        _check_common(self)


@dataclass
class EEAConfig(_Config):
    """Parameters of estimation–exploration; the defaults are the paper's where it
    gives them (populations of 60, 95 % crossover, 5 % mutation, stagnation
    150 generations, 2000 candidate tests, 100 held-out tests) and ours
    otherwise."""

    population: int = 60              # per population (even)
    n_populations: int = 2
    crossover: str = "gaussian"       # paper §II-E: Gaussian crossover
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
                                      # residual is charged to ε_p, see core.py)
    tol: float = 1e-3                 # solver tolerance (relative to the test's largest force)
    method: str = "auto"              # solver: Newton on lattices (ti_tendon.solve)
    disagreement: str = "scaled"      # "scaled": ‖d_A − d_B‖ in units of the target's RMS
                                      # response so far; "relative": ÷ ½(‖d_A‖ + ‖d_B‖)
                                      # (v1; prefers light loads, see docs/eea.md)
    test_space: str = "declared"      # candidate/random tests: "declared" (the target's
                                      # [inference] random ranges) | "vertical" (the
                                      # paper's "vertical tension at the input nodes")
    candidate_mode: str = "linear"    # "linear": tangent screening + exact check (see
                                      # choose_test); "exact": every candidate solved
    candidate_verify: int = 16        # candidates solved exactly in linear mode
    candidate_warm: str = "linear"    # warm start of candidate solves: "nearest" | "linear"
    candidate_max_iter: int = 600     # relaxation sweeps per candidate solve
    candidate_tol: float = 1e-3
    candidate_audit: bool = False     # linear mode: also solve every candidate, record agreement
    heldout_max_iter: int = 20000     # ... for the objective error
    heldout_tol: float = 1e-6
    refine: int = 0                   # Levenberg–Marquardt iterations on each population's
                                      # best model after each cycle's evolution (0: off)
    restart: str = "own"              # after a cycle: "own" — each population restarts from
                                      # its own best model; "shared" — every population from
                                      # the single best model of all (the paper's words)
    objective: str = "normalised"     # objective error per held-out test: "normalised" —
                                      # |d_model - d_target| / |d_target| (stacked, scaled);
                                      # "paper" — |dR| + |dx| (N + mm, unscaled; docs/eea.md)
    committee: int = 5                # models of the "committee" chooser (k >= 2)
    diagnose: int = 200               # candidates solved on the target and the best model per
                                      # choice for the score-error diagnosis (0: off)

    def __post_init__(self):
        _check_common(self)
        if self.restart not in ("own", "shared"):
            raise ValueError("restart must be 'own' or 'shared'")
        if self.objective not in ("normalised", "paper"):
            raise ValueError("objective must be 'normalised' or 'paper'")
        if self.committee < 2 or self.diagnose < 0:
            raise ValueError("committee must be >= 2 and diagnose >= 0")
        if self.n_populations < 1:
            raise ValueError("n_populations must be ≥ 1")
        if self.candidate_mode not in ("exact", "linear"):
            raise ValueError("candidate_mode must be 'exact' or 'linear'")
        if self.candidate_warm not in ("nearest", "linear"):
            raise ValueError("candidate_warm must be 'nearest' or 'linear'")
        if self.disagreement not in ("scaled", "relative"):
            raise ValueError("disagreement must be 'scaled' or 'relative'")
        if self.test_space not in ("declared", "vertical"):
            raise ValueError("test_space must be 'declared' or 'vertical'")
        if self.candidates < 1 or self.heldout < 1:
            raise ValueError("candidates and heldout must be ≥ 1")

"""Planar topology inference (paper §II-B, §II-D, §II-E): reusable pieces.

* `targets` — hidden networks with an ``[inference]`` setup: `load_target`,
  `Target` (test distributions: `Target.systematic_tests`,
  `Target.random_test(s)`; the black box: `Target.observe`).
* `streams` — which tests each command draws from which random stream
  (systematic, random, held-out, candidates); `loads` — tests to nodal loads.
* `canonical` — canonical forms (`reduce_network`, `canonical_form`);
  `similarity` — topological similarity and equivalence classes.
* `identify` — `check_identifiable`: refuses data that cannot depend on the
  network (one grounded node, reactions fixed by statics).
* `lattice` — the 5 x 5, 72-link candidate model: `build_lattice`, `Lattice`
  (`Lattice.patch` is the crossover patch).
* `config` — `GAConfig`, `EEAConfig` (the operators' parameters declared once).
* `operators` — `init_population`, `mutate`, `crossover`, `gaussian_crossover`,
  `make_children`, `crowding_pairing`, `crowding_replace`, `genome_distance`.
* `core` — the evolutionary core: `Population`, the `Objective` protocol
  (`ReactionObjective`, `StackedObjective`), the non-convergence `penalty`,
  `evaluate`, `staged_evaluate`, `generation`.
* `tangent` — the equilibrium's tangent (`tangent_stiffness`,
  `tangent_response`, `rest_length_jacobian`); `refine` — Levenberg–Marquardt
  on rest lengths.
* `fitness` — the planar GA's ε_p, ε, fitness and `evaluate` / `responses`.
* `ga` — `PlanarGA` (the planar GA); `eea` — estimation–exploration (`EEARun`).
* `draw` — drawing helpers; `figures` — the figures of the studies.

The study runners are `ti_tendon.studies.planar_ga` (``ti-tendon infer``) and
`ti_tendon.studies.eea` (``ti-tendon explore``).
"""
from ..checkpoint import load_checkpoint, save_checkpoint
from .config import EEAConfig, GAConfig
from .core import Objective, Population, ReactionObjective, StackedObjective
from .fitness import (Evaluation, evaluate, fitness_from_errors, per_test_errors, responses,
                      total_error)
from .ga import PlanarGA, Snapshot
from .identify import check_identifiable
from .lattice import Lattice, build_lattice, grid_links
from .operators import (crossover, crowding_pairing, crowding_replace, gaussian_crossover,
                        genome_distance, init_population, mutate)
from .targets import Target, bundled_targets, load_target, target_from_model

__all__ = [
    "Evaluation", "evaluate", "fitness_from_errors", "responses", "per_test_errors",
    "total_error", "GAConfig", "EEAConfig", "PlanarGA", "Snapshot", "crossover",
    "crowding_pairing", "crowding_replace", "gaussian_crossover", "genome_distance",
    "init_population", "load_checkpoint", "mutate", "save_checkpoint", "Lattice",
    "build_lattice", "grid_links", "Target", "bundled_targets", "load_target",
    "target_from_model", "Objective", "Population", "ReactionObjective", "StackedObjective",
    "check_identifiable",
]

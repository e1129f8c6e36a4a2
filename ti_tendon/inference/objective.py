"""What a target shows and how far a model is from it (estimation–exploration,
paper §II-E): `Observation` (a target's reactions and input locations under
tests), the held-out tests (`Heldout`, `make_heldout`) and a model's
objective error on them (`objective_error`).

Objective error of a model (`objective_error`): the maximum over the held-out
tests of ``‖d_model − d_target‖ / ‖d_target‖`` with the same stacking, the
scales s_F, s_u being the target's RMS |F| and |u| over the held-out tests
(‖·‖ over all grounded and input nodes).  The held-out tests are drawn from the
run's test space.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import REACTION_FLOOR, solve_pairs
from .lattice import Lattice
from .targets import Target
from .test_choice import _stack, _x0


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
    from ..errors import ModelError

    tests = np.asarray(tests, float).reshape(-1, target.n_inputs, 3)
    reac = target.observe(tests)             # checks convergence and non-zero reactions
    res = target.solve(tests)
    if not res.converged.all():              # (observe would have raised already)
        raise ModelError("the target does not reach equilibrium under a test", target.source)
    loc = res.positions[:, target.input_index]
    disp = loc - target.model.positions[target.input_index][None]
    return Observation(reac, loc, disp)


# ---- the objective error --------------------------------------------------------------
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


def paper_objective_from(reaction, displacement, heldout: Heldout) -> np.ndarray:
    """The paper's per-test objective (§II-E: "the Euclidean norm of the
    differences in measured reaction forces plus differences in location of
    input nodes"), read as ‖ΔR‖ + ‖Δx‖ (H,): ΔR over all grounded nodes (N),
    Δx over all input nodes (mm), unscaled (the paper gives no units or
    scaling; docs/eea.md lists the reading)."""
    H = len(heldout.tests)
    dr = np.asarray(reaction, float).reshape(H, -1) - heldout.obs.reaction.reshape(H, -1)
    dx = np.asarray(displacement, float).reshape(H, -1) - heldout.obs.displacement.reshape(H, -1)
    return np.linalg.norm(dr, axis=1) + np.linalg.norm(dx, axis=1)


OBJECTIVES = ("normalised", "paper")


def objective_error(lattice: Lattice, rest, heldout: Heldout, *, max_iter: int = 20000,
                    tol: float = 1e-6, start=None, kind: str = "normalised") -> dict:
    """Objective error of a model (L,) on held-out tests: max over tests of
    ``‖d_model − d_target‖ / ‖d_target‖`` (see the module docstring).  Returns
    {"error", "mean" (over tests), "per_test" (H,), "converged" (count),
    "reaction_rms", "location_rms", "error_normalised", "error_paper"}
    (reaction/location_rms: RMS over tests of the relative reaction and
    input-location errors alone).  ``kind``: which form is "error" / "mean" /
    "per_test" — ``"normalised"`` (above) or ``"paper"`` (`paper_objective_from`);
    both maxima are always returned."""
    if kind not in OBJECTIVES:
        raise ValueError(f"kind must be one of {OBJECTIVES}")
    H = len(heldout.tests)
    rest = np.asarray(rest, float).reshape(1, -1)
    pr = solve_pairs(lattice, np.repeat(rest, H, axis=0), heldout.tests, start,
                     max_iter=max_iter, tol=tol)
    x0 = _x0(lattice)[None]
    norm = objective_from(pr.reaction, pr.location - x0, heldout)
    paper = paper_objective_from(pr.reaction, pr.location - x0, heldout)
    per = norm if kind == "normalised" else paper
    rel = lambda m, t: np.linalg.norm((m - t).reshape(H, -1), axis=1) / np.maximum(
        np.linalg.norm(t.reshape(H, -1), axis=1), REACTION_FLOOR)
    rf = rel(pr.reaction, heldout.obs.reaction)
    ru = rel(pr.location - x0, heldout.obs.displacement)
    return {"error": float(per.max()), "mean": float(per.mean()), "per_test": per,
            "converged": int(pr.converged.sum()),
            "reaction_rms": float(np.sqrt(np.mean(rf ** 2))),
            "location_rms": float(np.sqrt(np.mean(ru ** 2))),
            "error_normalised": float(norm.max()), "error_paper": float(paper.max())}


def heldout_seed(seed: int) -> np.random.SeedSequence:
    """The held-out tests' stream (the same for every run and arm;
    `streams.explore_heldout_seed`)."""
    from .streams import explore_heldout_seed

    return explore_heldout_seed(seed)


def make_heldout(target: Target, seed: int, n: int, space: str = "declared") -> Heldout:
    """``n`` held-out tests from the held-out stream (`streams.explore_heldout`),
    in test space ``space``, and the target's responses to them."""
    from .streams import explore_heldout

    tests = explore_heldout(target, seed, n, space)
    return Heldout(tests, observe(target, tests))

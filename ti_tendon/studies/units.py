"""The ``units`` block of every study's summary (issue 21): a summary.json
describes itself without the source.

Each block maps a numeric key of the summary to its unit, wherever the key
sits in the file (``"relative_mean": "percent"`` holds for every
``relative_mean`` of every variant, posture and statistic); a key covers the
numbers beneath it, and a dotted ``"parent.key"`` (for a name that means
something else elsewhere in the file) is more specific than ``"key"``.  Conventions:
``"1"`` is dimensionless (a ratio or fraction, with what it is a ratio of in
brackets), ``"percent"`` a percentage (``12.0`` is 12 %, not 0.12),
``"count"`` a whole number of things; keys not listed are labels, flags,
seeds or settings without a unit.  The package's units are mm, N and MPa
(EA in N); angles are degrees and times seconds throughout.
"""
from __future__ import annotations

__all__ = ["CANONICAL_REPORT", "CANONICAL_CLASSES", "EXPLORE", "INFER", "ROBUSTNESS",
           "SENSITIVITY", "explore_units"]

_BASE = {"length": "mm", "force": "N", "modulus": "MPa", "angle": "degree", "time": "s"}

_CHANGES = {
    "relative_mean": "percent", "relative_sd": "percent", "relative_median": "percent",
    "absolute_mean": "N", "absolute_sd": "N", "absolute_median": "N",
    "relative_q1": "percent", "relative_q3": "percent", "absolute_q1": "N", "absolute_q3": "N",
    "n_absolute": "count", "n_relative": "count",
}

SENSITIVITY = {
    **_BASE,
    "residual": "N", "iterations": "count",
    "proximal_slip": "N", "terminal_slip": "N",
    "ratio": "1 (proximal_slip / terminal_slip)",
    "slip_ratio": "1 (proximal : terminal slip tension; per network of 'networks')",
    "lateral_band_angle_pip": "degree",
    **_CHANGES,
    "terminal_to_central": "1 (terminal : central slip tension)",
    "terminal_to_central_mean": "1 (terminal : central slip tension)",
    "terminal_to_central_range": "1 (terminal : central slip tension)",
    "lee_2008": "1 (terminal : central slip tension)",
    "palmar_shift_deg": "degree",
    "prestrain": "1 (strain)", "prestrain_percent": "percent",
    "band_tension": "N", "band_tension_at_drawing": "N", "band_tension_nominal": "N",
    "postures": "degree (MCP, PIP, DIP flexion)",
    "build_seconds": "s", "solve_seconds": "s",
}

ROBUSTNESS = {
    **_BASE,
    **_CHANGES,
    "n_samples": "count", "n_done": "count", "n": "count",
    "fraction": "1 (fraction of the samples)", "converged_fraction": "1 (fraction of the samples)",
    "slip_ratio": "1 (proximal : terminal slip tension)",
    "relative_means": "percent",
    "terminal_to_central_mean": "1 (terminal : central slip tension)",
    "terminal_to_central_range": "1 (terminal : central slip tension)",
    "palmar_shift_deg": "degree",
    "band_tension_max": "N", "form_residual_max": "N", "settle_move_max": "mm",
    # the sampled parameters (``ranges`` low/high and each sample's ``parameters``)
    "length_scale": "1 (factor on the segment lengths)",
    "length_metacarpal": "1 (factor)", "length_proximal": "1 (factor)",
    "length_middle": "1 (factor)", "length_distal": "1 (factor)",
    "radius_scale": "1 (factor on the bone radii)",
    "junction_shift": "1 (fraction of the proximal phalanx)",
    "junction_angle": "degree", "lateral_angle": "degree",
    "insertion_shift": "1 (fraction of the phalanx)",
    "convergence_shift": "1 (fraction of the middle phalanx)",
    "ps_margin": "mm", "ts_margin": "mm",
    "interosseous_palmar": "1 (component of the line of action)",
    "interosseous_outward": "1 (component of the line of action)",
    "interosseous_input": "1 (fraction of the metacarpal)",
    "seconds": "s",
}

INFER = {
    **_BASE,
    "tests": "N (per test, the force [x, y, z] at each input node, in inputs order)",
    "best_fitness": "1 (1 - error on the tests so far)",
    "heldout_error": "1 (relative error, ½ mean + ½ max over the held-out tests)",
    "heldout_mean_error": "1 (relative error, mean over the held-out tests)",
    "evaluations": "count (network simulations, cumulative)",
    "generations": "count",
    "score": "1 (topological similarity, 0..1)",
    "matched": "count (strings)", "missing": "count (strings)", "extra": "count (strings)",
    "strings": "count", "junctions": "count",
    "wall_seconds": "s", "solver_seconds": "s", "evaluations_per_second": "1/s",
}


def explore_units(objective: str = "normalised") -> dict:
    """``explore``'s block; the objective error is dimensionless in its
    normalised form and N + mm in the paper's (|dR| + |dx|)."""
    err = ("1 (normalised objective error, see objective_error)" if objective == "normalised"
           else "N + mm (the paper's |dR| + |dx|, see objective_error)")
    return {
        **_BASE,
        "error": err, "mean": err, "se": err,
        "heldout_mean": err,
        "error_normalised": "1 (normalised objective error)",
        "error_paper": "N + mm (the paper's |dR| + |dx|)",
        "similarity": "1 (topological similarity, 0..1)",
        "edge_fraction_mean": "1 (fraction of the tests)",
        "repeat_fraction_mean": "1 (fraction of the tests)",
        "stall_fraction": "1 (fraction of the cycles)", "stall_fraction_mean": "1 (fraction)",
        "spearman": "1 (rank correlation)", "spearman_mean": "1 (rank correlation)",
        "top10_overlap": "1 (fraction)",
        "p_values_by_arm": "1 (probability)",
        "reaction_rms": "1 (RMS relative reaction error)",
        "location_rms": "1 (RMS relative input-location error)",
        "p_values": "1 (probability)",
        "generations": "count", "networks_solved": "count", "n_tests": "count",
        "runs": "count",
        "seconds": "s", "choice_seconds": "s", "wall_seconds": "s", "wall_seconds_legs": "s",
        "tests": "N (per test, the force [x, y, z] at each input node, in inputs order)",
        "magnitude_mean": "N", "magnitude_min": "N", "magnitude_max": "N",
        "angle_deg": "degree",
        "edge_fraction": "1 (fraction of the tests)", "low_fraction": "1 (fraction of the tests)",
        "coverage": "1 (fraction of the test space's cells)",
        "rest": "mm (rest length of each lattice string)",
        "score": "1 (topological similarity, 0..1)",
    }


EXPLORE = explore_units()

CANONICAL_REPORT = {
    **_BASE,
    "tests": "N (per test, the force [x, y, z] at each input node, in inputs order)",
    "rest_length": "mm", "EA": "N",
    "max_tension_N": "N",
    "max_reaction_difference_N": "N", "max_reaction_difference_rel": "1 (relative)",
    "max_input_position_difference_mm": "mm",
    "per_test_reaction_difference_N": "N", "per_test_input_position_difference_mm": "mm",
    "largest_reaction_N": "N", "junction_distance_mm": "mm",
    "score": "1 (topological similarity, 0..1)",
    "taut_in_tests": "count", "n_tests": "count", "counts": "count",
    "matched": "count (strings)", "missing": "count (strings)", "extra": "count (strings)",
    "junctions.matched": "mm (the third entry of each [model node, target node, distance])",
    "thresholds": "1 (relative tolerances and a force factor, see docs/canonical.md)",
}

CANONICAL_CLASSES = {
    **CANONICAL_REPORT,
    "heldout_reaction_error": "1 (max held-out |dR| / |R_target|)",
    "heldout_difference": "1 (max held-out |dR| / |R_target| between two models)",
    "similarity_to_target": "1 (topological similarity, 0..1)",
}

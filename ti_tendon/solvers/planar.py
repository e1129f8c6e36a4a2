"""The specialised planar relaxation (placeholder until the kernel lands)."""
from __future__ import annotations


def relax_planar(solver, model, params, state):
    return solver._solve_general(model, params, state)

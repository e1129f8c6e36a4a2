"""Solver objects, one per method, each with one method ``solve(model, params, state) -> Result``.

* `Relaxation` — the paper's relaxation (Nesterov-accelerated block Jacobi,
  or plain damped block Jacobi), general 3-D kernel with bones and planes,
  strings as chains of springs or exact (``string_model``); planar models
  without bones can take the specialised 2-D kernel with the topology baked
  in at compile time (``kernel="planar"``).
* `Newton` — Newton's method per network with an energy line search, for
  networks of strings and rods without bones, planes or particles.

`ti_tendon.solve` builds `Params` and `State` from its keyword overrides and
picks one of these (``method="auto"``).
"""
from .common import SolverOptions
from .newton import Newton
from .relaxation import Relaxation

__all__ = ["SolverOptions", "Relaxation", "Newton"]

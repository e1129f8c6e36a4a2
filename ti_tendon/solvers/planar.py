"""Driver of the specialised planar relaxation kernel (`ti_tendon.kernels.planar`).

Kernels are built once per structure and process; the key is the structure
itself (node count, element ends and kinds, fixed nodes), so two models with
the same structure share one compiled kernel whatever their rest lengths,
moduli, loads or positions.
"""
from __future__ import annotations

import warnings

import numpy as np

from .. import runtime
from ..model import Model
from ..physics import tension_only
from ..results import Result
from ..state import Params, State
from .common import ALPHA, BETA_MAX, contiguous, precision, stiffness_floor

_KERNELS: dict = {}


def structure_key(model: Model) -> tuple:
    """What the planar kernel bakes in: node count, element ends and kinds, fixed nodes."""
    return (model.n_nodes, tuple(map(tuple, model.ends.tolist())),
            tuple(bool(s) for s in tension_only(model.kind)), tuple(model.fixed.tolist()))


def kernel_for(model: Model):
    """The compiled-on-first-use planar kernel of ``model``'s structure."""
    key = structure_key(model)
    kernel = _KERNELS.get(key)
    if kernel is None:
        from ..kernels.planar import planar_kernel

        n, ends, is_string, fixed = key
        ptr, elem, sign = model.incidence_ptr, model.incidence_element, model.incidence_sign
        incidence = tuple(tuple((int(elem[s]), float(sign[s])) for s in range(ptr[i], ptr[i + 1]))
                          for i in range(n))
        kernel = _KERNELS[key] = planar_kernel(n, ends, is_string, fixed, incidence)
    return kernel


def relax_planar(solver, model: Model, params: Params, state: State) -> Result:
    """Relax with the planar kernel; ``solver`` is the `Relaxation` that chose it."""
    if params.step_cap is not None:
        raise ValueError("per-network step caps (step_cap=) need the general relaxation kernel")
    from ..kernels.relax import CPU_GRAIN

    opts = solver.options
    batch, n, E = params.batch, model.n_nodes, model.n_internal
    tol_b = opts.tolerances(params)
    c = contiguous
    x, vel = c(state.positions).copy(), c(state.velocity).copy()
    kcount = np.ascontiguousarray(state.momentum_count, np.int32).copy()
    k_axial = c(params.k_axial)
    k_floor = stiffness_floor(model, k_axial)
    iters = np.zeros(batch, np.int32)
    residual = np.zeros(batch, x.dtype)
    done = np.zeros(batch, np.int32)
    y = np.zeros((batch, n, 2), x.dtype)
    fe = np.zeros((batch, E, 2), x.dtype)
    ke = np.zeros((batch, E, 3), x.dtype)
    tension = np.zeros((batch, E), x.dtype)
    force = np.zeros((batch, n, 3), x.dtype)
    grain = CPU_GRAIN if runtime.on_cpu() and batch * CPU_GRAIN < 2**31 else 1
    with warnings.catch_warnings():   # unrolling the structure is the point here
        warnings.filterwarnings("ignore", "You are unrolling", SyntaxWarning)
        kernel_for(model)(x, vel, kcount, c(params.loads), c(params.rest_length), k_axial,
                          c(k_floor), c(model.step_cap), c(tol_b), iters, residual, done, y,
                          fe, ke, tension, force, int(opts.max_iter), ALPHA[solver.momentum],
                          BETA_MAX, 1 if solver.momentum else 0, grain)
    return Result(model=model,
                  state=State(x.astype(float), vel.astype(float), kcount,
                              np.full((batch, n), -1, np.int32)),
                  rest_length=params.rest_length, stiffness=params.stiffness, loads=params.loads,
                  tension_internal=tension.astype(float), node_force=force.astype(float),
                  contact_force=np.zeros((batch, n, 3)),
                  contact_bone=np.full((batch, n), -1, np.int32),
                  iterations=iters.astype(int), residual=residual.astype(float),
                  tolerance=tol_b, converged=done.astype(bool), method=solver.name,
                  precision=precision())

"""Newton's method per network, for networks of strings and rods without bones,
planes or particles (the GA and estimation–exploration lattices).

The kernel (`ti_tendon.kernels.newton`) factors each network's banded reduced
stiffness in a scratch array and line-searches on the potential energy, with a
continuation on the stiffness of slack strings.  Free nodes are numbered by
reverse Cuthill–McKee (`Model.free_rank`) to keep the band narrow: on the 5×5 lattices the
half-bandwidth is 13 DOFs of 46.  A network Newton cannot finish (a rod in
compression makes the energy non-convex, a mechanism makes the stiffness
singular, the line search fails, or `MAX_ITER` is reached) is handed to the
relaxation from its own start; ``Result.fallback`` marks those networks and
their ``iterations`` are then the relaxation's sweeps.
"""
from __future__ import annotations

import numpy as np

from .. import runtime
from ..model import Model
from ..physics import tension_only
from ..results import Result
from ..state import Params, State
from .common import SolverOptions, contiguous, merge, precision

# Prototype on GA lattices: 15 iterations mean, 35 max from a cold start.
MAX_ITER = 100
# Largest reduced system Newton takes on (DOFs) and band work (n_dof·(bw+1)²
# multiply–adds per factorisation); larger networks go to the relaxation.
# Measured (tol 1e-6, 200 networks, planar grids with diagonals, rest lengths
# 0.97–1.15 × span, two loaded corners): 5×5 (44 DOFs) Newton 18× the
# relaxation; 8×8 (122 DOFs) 3.2× (21 % handed back after 100 iterations);
# 12×12 (282 DOFs, 85 % of strings slack) 0.75× — there the active set keeps
# changing and Newton needs 130–650 iterations, so nearly all are handed back.
# What limits Newton is slackness more than size, and a hand-back costs at most
# its 100 iterations, so the limits below only bound the factor's memory.
MAX_DOF = 1500
MAX_BAND_WORK = 2_000_000


def dof_numbering(model: Model, dim: int) -> tuple[np.ndarray, int, int]:
    """(dof, n_dof, bw): the first DOF of each node (-1 for fixed nodes), the
    number of DOFs and the half-bandwidth, free nodes in the model's reverse
    Cuthill–McKee order (`Model.free_rank`)."""
    rank = model.free_rank
    dof = np.where(rank >= 0, rank * dim, -1).astype(np.int32)
    return dof, int((rank >= 0).sum() * dim), model.free_band * dim + dim - 1


def _planar(model: Model, params: Params, state: State) -> bool:
    return bool(np.all(state.positions[..., 2] == 0.0) and np.all(params.loads[..., 2] == 0.0))


class Newton:
    """Newton's method with an energy line search, one network per thread."""

    MAX_ITER = MAX_ITER
    name = "newton"

    def __init__(self, options: SolverOptions = SolverOptions()):
        self.options = options

    @staticmethod
    def applies(model: Model, params: Params | None = None, state: State | None = None) -> bool:
        """Strings and rods only (no bones, planes or segmented strings), and a
        reduced system small enough for the banded factor."""
        if model.has_bones or model.has_planes or model.has_segmented:
            return False
        dim = 2 if params is not None and state is not None and _planar(model, params,
                                                                        state) else 3
        _, n_dof, bw = dof_numbering(model, dim)
        return n_dof <= MAX_DOF and n_dof * (bw + 1) ** 2 <= MAX_BAND_WORK

    def solve(self, model: Model, params: Params, state: State) -> Result:
        """Solve the B networks of ``params`` from ``state``; networks Newton
        cannot finish are relaxed (``Result.fallback``)."""
        runtime.started()
        from ..kernels.newton import CONVERGED, EPS_START, EPS_WARM, newton
        from ..kernels.relax import CPU_GRAIN

        opts = self.options
        batch, n, E = params.batch, model.n_nodes, model.n_internal
        dim = 2 if _planar(model, params, state) else 3
        dof, n_dof, bw = dof_numbering(model, dim)
        tol_b = opts.tolerances(params)
        c = contiguous
        fdt = runtime.float_dtype()
        x = c(state.positions).copy()
        x0 = np.empty_like(x)
        iters = np.zeros(batch, np.int32)
        residual = np.zeros(batch, fdt)
        status = np.zeros(batch, np.int32)
        tension = np.zeros((batch, E), fdt)
        force = np.zeros((batch, n, 3), fdt)
        H = np.empty((batch, max(n_dof, 1), bw + 1), fdt)   # scratch: assembled in the kernel
        g = np.empty((batch, max(n_dof, 1)), fdt)
        step = np.empty_like(g)
        grain = CPU_GRAIN if runtime.on_cpu() and batch * CPU_GRAIN < 2**31 else 1
        newton(x, x0, c(params.loads), c(params.rest_length), c(params.k_axial),
               tension_only(model.kind).astype(np.int32),
               np.ascontiguousarray(model.law, np.int32), c(model.law_params),
               np.ascontiguousarray(model.ends), dof, c(tol_b), iters,
               residual, status, tension, force, H, g, step,
               min(int(opts.max_iter), MAX_ITER), n_dof, bw,
               EPS_WARM if opts.warm else EPS_START, dim, model.nonlinear_law, grain)
        xs = x.astype(float)
        result = Result(model=model, state=State(xs, np.zeros_like(xs),
                                                 np.zeros(batch, np.int32),
                                                 np.full((batch, n), -1, np.int32)),
                        rest_length=params.rest_length, stiffness=params.stiffness,
                        loads=params.loads, tension_internal=tension.astype(float),
                        node_force=force.astype(float), contact_force=np.zeros((batch, n, 3)),
                        contact_bone=np.full((batch, n), -1, np.int32),
                        iterations=iters.astype(int), residual=residual.astype(float),
                        tolerance=tol_b, converged=status == CONVERGED, method=self.name,
                        precision=precision())
        failed = np.nonzero(status != CONVERGED)[0]
        result.fallback = np.zeros(batch, bool)
        if failed.size == 0:
            return result
        from .relaxation import Relaxation
        relaxed = Relaxation(opts).solve(model, params.take(failed), state.take(failed))
        ok = np.setdiff1d(np.arange(batch), failed)
        out = merge([(ok, result.take(ok)), (failed, relaxed)], model, params, self.name, tol_b)
        out.fallback = np.isin(np.arange(batch), failed)
        return out

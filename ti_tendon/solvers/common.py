"""What every solver shares: tolerances, array packing and the `Result` it returns."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import runtime
from ..model import Model
from ..results import Result
from ..state import Params, State

# Step factor and momentum cap of the block-Jacobi relaxation.  The node
# stiffness includes every element's k n nᵀ, so λmax(D⁻¹K) ≤ 2 and a step of
# 1/2 is safe for Nesterov on any network; 0.9 was 1.4× faster on GA lattices
# but diverges on segmented (chain-like) strings.  Jacobi alone is stable to ~1.
ALPHA = {True: 0.5, False: 0.7}
BETA_MAX = 0.9995
DEFAULT_TOL = {"f64": 1e-6, "f32": 1e-3}      # relative to the largest load
DEFAULT_ABS_TOL = {"f64": 1e-9, "f32": 1e-5}  # N, for unloaded networks


@dataclass(frozen=True)
class SolverOptions:
    """Convergence test shared by every method: a network has converged when
    every free degree of freedom's unbalanced force (after its constraint) is
    at most ``tol × max |load|`` N, or ``abs_tol`` N when it carries no load.
    ``None`` takes the precision's default (f64: 1e-6 and 1e-9 N).  ``warm``:
    the start is a nearby equilibrium (`solve`'s ``state``), which Newton's
    slack continuation uses (`ti_tendon.kernels.newton.EPS_WARM`)."""

    tol: float | None = None
    abs_tol: float | None = None
    max_iter: int = 200_000
    warm: bool = False

    def tolerances(self, params: Params) -> np.ndarray:
        """(B,) absolute force tolerance of each network, N."""
        prec = precision()
        rel = DEFAULT_TOL[prec] if self.tol is None else float(self.tol)
        absolute = DEFAULT_ABS_TOL[prec] if self.abs_tol is None else float(self.abs_tol)
        peak = params.peak_load()
        return np.where(peak > 0, rel * peak, absolute)


def stiffness_floor(model: Model, k_axial: np.ndarray) -> np.ndarray:
    """(B, N) N/mm added to every node's stiffness diagonal in the relaxation: 1e-6
    of its elements' axial stiffness (so a node with nothing taut around it still
    has an invertible block), and 1e-12 where a node has none."""
    floor = np.full((k_axial.shape[0], model.n_nodes), 1e-12)
    np.add.at(floor.T, model.ends[:, 0], 1e-6 * k_axial.T)
    np.add.at(floor.T, model.ends[:, 1], 1e-6 * k_axial.T)
    return floor


def precision() -> str:
    return "f64" if runtime.float_dtype() == np.float64 else "f32"


def contiguous(a, dtype=None):
    return np.ascontiguousarray(a, dtype=runtime.float_dtype() if dtype is None else dtype)


def merge(results: list[tuple[np.ndarray, Result]], model: Model, params: Params, method: str,
          tol_b) -> Result:
    """One Result of the whole batch from Results of parts (index arrays into it)."""
    first = results[0][1]
    out = {}
    for name in ("tension_internal", "node_force", "contact_force", "contact_bone",
                 "iterations", "residual", "converged"):
        proto = getattr(first, name)
        arr = np.zeros((params.batch,) + proto.shape[1:], proto.dtype)
        for idx, r in results:
            arr[idx] = getattr(r, name)
        out[name] = arr
    st = first.state
    pos = np.zeros((params.batch,) + st.positions.shape[1:])
    vel = np.zeros_like(pos)
    kc = np.zeros(params.batch, np.int32)
    cb = np.full(pos.shape[:2], -1, np.int32)
    for idx, r in results:
        pos[idx] = r.state.positions
        vel[idx] = r.state.velocity
        kc[idx] = r.state.momentum_count
        if r.state.contact_bone is not None:
            cb[idx] = r.state.contact_bone
    return Result(model=model, state=State(pos, vel, kc, cb), rest_length=params.rest_length,
                  stiffness=params.stiffness, loads=params.loads, tolerance=tol_b,
                  method=method, precision=first.precision, **out)

"""`ti_tendon.solve`: the stable convenience entry point over the solver objects.

Many networks of one structure (same nodes and elements) are solved in one
launch: pass any of ``rest_length`` (B, n_elements), ``modulus`` (B,
n_elements), ``loads`` (B, nodes, 3) or ``positions`` (B, nodes, 3) with a
leading batch axis.  ``positions`` are the starting positions and also place the
fixed nodes.  ``state`` warm-starts from an earlier `Result` or `State`
(inference children start from their parent's equilibrium).

`solve` turns these overrides into a `Params` (per-network quantities) and a
`State` (start), picks a solver object (`ti_tendon.solvers`) by ``method`` and
returns its `Result`.

Convergence: a network has converged when every free degree of freedom has an
unbalanced force (after its plane or contact constraint) of at most
``tol × max |load|`` newtons, or ``abs_tol`` when it carries no load.
"""
from __future__ import annotations

import numpy as np

from . import runtime
from .model import STRING, Model
from .results import Result
from .solvers import Newton, Relaxation, SolverOptions
from .solvers.common import DEFAULT_ABS_TOL, DEFAULT_TOL  # noqa: F401  (documented defaults)
from .state import Params, State

METHODS = ("auto", "relax", "newton", "jacobi", "accelerated")
# 'accelerated' is the earlier name of 'relax' (kept so existing scripts run)


def default_method() -> str:
    """What 'auto' (and no method) means: ``TI_TENDON_METHOD`` from the
    environment when set (e.g. ``relax``, to time a study on the relaxation
    alone — worker processes inherit it), else 'auto'."""
    import os

    method = os.environ.get("TI_TENDON_METHOD", "") or "auto"
    if method not in METHODS:
        raise ValueError(f"TI_TENDON_METHOD={method!r}: choose one of {', '.join(METHODS)}")
    return method


def expand_positions(model: Model, user_positions: np.ndarray) -> np.ndarray:
    """Positions of all nodes from user-node positions (..., n_user, 3): string
    particles go evenly on the straight line between their string's ends."""
    user_positions = np.asarray(user_positions, dtype=float)
    if user_positions.shape[-2] == model.n_nodes:
        return user_positions.copy()
    out = np.empty(user_positions.shape[:-2] + (model.n_nodes, 3))
    out[..., : model.n_user_nodes, :] = user_positions
    for e, path in zip(model.elements, model.paths):
        if e.kind == STRING and e.segments > 1:
            pa = user_positions[..., path[0], :]
            pb = user_positions[..., path[-1], :]
            for s, node in enumerate(path[1:-1], start=1):
                out[..., node, :] = pa + (pb - pa) * (s / e.segments)
    return out


def _batched(value, shape_tail, name, batch):
    arr = np.asarray(value, dtype=float)
    if arr.shape == shape_tail:
        arr = arr[None]
    if arr.ndim != len(shape_tail) + 1 or arr.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (B, {', '.join(map(str, shape_tail))}), "
                         f"got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    if batch is not None and arr.shape[0] not in (1, batch):
        raise ValueError(f"{name} has batch size {arr.shape[0]}, others have {batch}")
    return arr


def make_params(model: Model, *, rest_length=None, modulus=None, loads=None, positions=None,
                bone_radius=None, step_cap=None,
                batch: int | None = None) -> tuple[Params, np.ndarray | None]:
    """`Params` from per-named-element / per-node overrides (shapes as in `solve`),
    and the expanded start positions (B, N, 3) when ``positions`` was given.
    ``batch``: the batch size when no override has one (default 1)."""
    n, ne = model.n_nodes, model.n_elements
    default_batch, batch = batch, None
    named_rest = named_mod = None
    if rest_length is not None:
        named_rest = _batched(rest_length, (ne,), "rest_length", batch)
        batch = named_rest.shape[0]
        if np.any(named_rest <= 0):
            raise ValueError("rest_length must be positive")
    if modulus is not None:
        named_mod = _batched(modulus, (ne,), "modulus", batch)
        batch = batch or named_mod.shape[0]
        if np.any(named_mod <= 0):
            raise ValueError("modulus must be positive")

    def nodal(value, name):
        nonlocal batch
        arr = np.asarray(value, dtype=float)
        tail = (arr.shape[-2], 3) if arr.ndim >= 2 else (n, 3)
        if tail[0] not in (model.n_user_nodes, n):
            raise ValueError(f"{name} must have shape (B, {model.n_user_nodes} or {n}, 3), "
                             f"got {arr.shape}")
        arr = _batched(arr, tail, name, batch)
        batch = batch or arr.shape[0]
        return arr

    radii = None
    if bone_radius is not None:
        radii = _batched(bone_radius, (len(model.bone_names),), "bone_radius", batch)
        batch = batch or radii.shape[0]
        if np.any(radii <= 0):
            raise ValueError("bone_radius must be positive")
    caps = None
    if step_cap is not None:
        caps = _batched(step_cap, (n,), "step_cap", batch)
        batch = batch or caps.shape[0]
        if np.any(caps <= 0):
            raise ValueError("step_cap must be positive")
    load_arr = nodal(loads, "loads") if loads is not None else None
    pos_arr = nodal(positions, "positions") if positions is not None else None
    batch = batch or default_batch or 1

    def full(arr, default):
        if arr is None:
            return np.broadcast_to(default, (batch,) + default.shape).copy()
        return np.broadcast_to(arr, (batch,) + arr.shape[1:]).copy()

    rest = model.internal_rest_lengths(full(named_rest, model.named_rest_lengths()))
    modulus_named = np.array([e.modulus for e in model.elements])
    stiff = model.internal_stiffness(full(named_mod, modulus_named))
    if load_arr is not None and load_arr.shape[1] != n:
        tmp = np.zeros((load_arr.shape[0], n, 3))
        tmp[:, : model.n_user_nodes] = load_arr
        load_arr = tmp
    start = None if pos_arr is None else full(expand_positions(model, pos_arr), model.positions)
    supports = start if start is not None else full(None, model.positions)
    return Params(rest, stiff, full(load_arr, model.loads), supports,
                  None if radii is None else full(radii, model.bone_radius),
                  None if caps is None else full(caps, model.step_cap)), start


def make_state(model: Model, params: Params, start=None, state=None) -> State:
    """The start `State`: ``state`` (a `State` or `Result`, warm start) with the
    supports of ``params``, else at rest at ``start`` (default: the supports)."""
    batch, n = params.batch, model.n_nodes
    if state is None:
        return State.at(params.supports if start is None else start)
    st = state.state if isinstance(state, Result) else state
    if st.positions.shape[1:] != (n, 3) or st.positions.shape[0] not in (1, batch):
        raise ValueError("state does not match the model and batch")
    x = np.broadcast_to(st.positions, (batch, n, 3)).copy()
    vel = np.broadcast_to(st.velocity, (batch, n, 3)).copy()
    kcount = np.broadcast_to(st.momentum_count, (batch,)).astype(np.int32).copy()
    cb = (np.full((batch, n), -1, np.int32) if st.contact_bone is None
          else np.broadcast_to(st.contact_bone, (batch, n)).astype(np.int32).copy())
    if start is not None:  # new supports
        x[:, model.fixed] = start[:, model.fixed]
    return State(x, vel, kcount, cb)


def choose_solver(model: Model, params: Params, state: State, method: str,
                  options: SolverOptions, callback=None, callback_every: int = 0):
    """The solver object for ``method``; 'auto' takes Newton where it applies
    (`Newton.applies`: strings and rods only, no bones, planes or particles,
    small enough for its banded factor) and no callback is asked for, else the
    relaxation."""
    if method == "auto":
        method = ("newton" if callback is None and Newton.applies(model, params, state)
                  else "relax")
    if method == "newton":
        if not Newton.applies(model, params, state):
            raise ValueError("Newton's method needs a network of strings and rods without "
                             "bones, planes or segmented strings; use method='relax'")
        if callback is not None:
            raise ValueError("callbacks are called by the relaxation only; use method='relax'")
        return Newton(options)
    return Relaxation(options, momentum=method in ("relax", "accelerated"),
                      callback=callback, callback_every=callback_every)


def solve(model: Model, *, rest_length=None, modulus=None, loads=None, positions=None,
          bone_radius=None, step_cap=None, state=None, tol: float | None = None, abs_tol: float | None = None,
          max_iter: int = 200_000, method: str | None = None, arch: str = "cpu",
          precision: str = "f64", callback=None, callback_every: int = 0) -> Result:
    """Solve one network or a batch for equilibrium.

    Parameters (all optional; B is the batch size, taken from whichever
    override has one, else 1):
      rest_length (B, n_elements) mm and modulus (B, n_elements) MPa, per named
        element in `model.element_names` order;
      loads (B, n_user_nodes or n_nodes, 3) N — replaces the model's loads;
      positions (B, n_user_nodes or n_nodes, 3) mm — starting positions, which
        also place the fixed nodes; particles are interpolated when omitted;
      bone_radius (B, n_bones) mm — each network's bone radii (`model.bone_names`
        order), so one batch can hold fingers of different sizes;
      step_cap (B, n_nodes) mm — each network's largest relaxation step per node
        (default `Model.step_cap`, from the model's own drawing): with several
        fingers in one batch, each finger's own model's, so that each answer is
        what the finger gives solved alone (general relaxation kernel only);
      state: a `Result` or `State` to warm-start from (positions, momentum,
        contact set); fixed nodes are then taken from ``positions`` if given;
      tol: relative tolerance on the unbalanced force (default 1e-6 in f64,
        1e-3 in f32) × the largest load of each network; abs_tol in N for
        unloaded networks (default 1e-9 in f64);
      max_iter: sweeps (relaxation) per network — Newton takes at most
        `Newton.MAX_ITER` iterations and hands a network it cannot finish to the
        relaxation with this budget;
      method: 'auto' (default: Newton where it applies, else the relaxation;
        ``TI_TENDON_METHOD`` in the environment can pin it, see `default_method`),
        'relax' (accelerated relaxation; 'accelerated' is its earlier name),
        'jacobi' (plain damped block Jacobi) or 'newton';
      arch: 'cpu', 'cuda', 'vulkan', 'metal', 'gpu'; precision: 'f64' or 'f32';
      callback(sweep, state, residual, internal_tension): called every
        ``callback_every`` sweeps of the relaxation (e.g. to record it).
    Returns a `Result` (numpy arrays with a leading batch axis; `.to_dict(b)`).
    """
    method = default_method() if method in (None, "auto") else method
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
        raise ValueError("max_iter must be a non-negative whole number")
    runtime.ensure(arch, precision)
    default_batch = None
    if state is not None and all(v is None for v in (rest_length, modulus, loads, positions,
                                                     bone_radius, step_cap)):
        default_batch = (state.state if isinstance(state, Result) else state).positions.shape[0]
    params, start = make_params(model, rest_length=rest_length, modulus=modulus, loads=loads,
                                positions=positions, bone_radius=bone_radius,
                                step_cap=step_cap,
                                batch=default_batch)
    st = make_state(model, params, start, state)
    options = SolverOptions(tol=tol, abs_tol=abs_tol, max_iter=int(max_iter),
                            warm=state is not None)
    solver = choose_solver(model, params, st, method, options, callback, callback_every)
    return solver.solve(model, params, st)

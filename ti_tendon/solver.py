"""The solver driver: packs a `Model` and per-network overrides into arrays,
launches the relaxation kernel, and returns a `Result`.

Many networks of one structure (same nodes and elements) are solved in one
launch: pass any of ``rest_length`` (B, n_elements), ``modulus`` (B,
n_elements), ``loads`` (B, nodes, 3) or ``positions`` (B, nodes, 3) with a
leading batch axis.  ``positions`` are the starting positions and also place the
fixed nodes.  ``state`` warm-starts from an earlier `Result` or `State`
(inference children start from their parent's equilibrium).

Convergence: a network has converged when every free degree of freedom has an
unbalanced force (after its plane or contact constraint) of at most
``tol × max |load|`` newtons, or ``abs_tol`` when it carries no load.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import runtime
from .model import BONE, ROD, STRING, Model
from .results import Result

DEFAULT_TOL = {"f64": 1e-6, "f32": 1e-3}   # relative to the largest load
DEFAULT_ABS_TOL = {"f64": 1e-9, "f32": 1e-5}  # N, for unloaded networks
METHODS = ("accelerated", "jacobi")
# Step factor and momentum cap of the block-Jacobi relaxation.  The node
# stiffness includes every element's k n nᵀ, so λmax(D⁻¹K) ≤ 2 and a step of
# 1/2 is safe for Nesterov on any network; 0.9 was 1.4× faster on GA lattices
# but diverges on segmented (chain-like) strings.  Jacobi alone is stable to ~1.
ALPHA = {"accelerated": 0.5, "jacobi": 0.7}
BETA_MAX = 0.9995
# A node within this relative distance of a bone surface touches it (float rounding).
CONTACT_EPS = {"f64": 1e-9, "f32": 2e-6}


@dataclass
class State:
    """What changes during a solve, for B networks: positions (B, N, 3) mm,
    velocity (B, N, 3) mm per sweep, and the momentum counter (B,)."""

    positions: np.ndarray
    velocity: np.ndarray
    momentum_count: np.ndarray

    @classmethod
    def at(cls, positions: np.ndarray) -> "State":
        positions = np.array(positions, dtype=float)
        return cls(positions, np.zeros_like(positions),
                   np.zeros(positions.shape[0], np.int32))


class _Packed:
    """Static, per-structure arrays for the kernel (cached on the model)."""

    def __init__(self, model: Model):
        n, ends = model.n_nodes, model.ends
        incident = [[] for _ in range(n)]
        for e, (a, b) in enumerate(ends):
            incident[a].append((e, 1.0))
            incident[b].append((e, -1.0))
        self.inc_ptr = np.cumsum([0] + [len(x) for x in incident]).astype(np.int32)
        self.inc_elem = np.array([e for x in incident for e, _ in x] or [0], np.int32)
        self.inc_sign = np.array([s for x in incident for _, s in x] or [0.0])
        self.ends = np.ascontiguousarray(ends, np.int32)
        self.kind = np.ascontiguousarray(model.kind, np.int32)
        self.fixed = model.fixed.astype(np.int32)
        self.can_contact = model.contact.astype(np.int32)
        self.bones = np.ascontiguousarray(model.bone_nodes.reshape(-1, 2), np.int32)
        self.bone_r = np.ascontiguousarray(model.bone_radius, float)
        if self.bones.shape[0] == 0:   # Taichi needs non-empty arrays
            self.bones = np.zeros((1, 2), np.int32)
            self.bone_r = np.zeros(1)
            self.n_bones = 0
        else:
            self.n_bones = self.bones.shape[0]
        # The step cap: a quarter of the shortest element at the node.
        seg = np.linalg.norm(model.positions[ends[:, 1]] - model.positions[ends[:, 0]], axis=1)
        seg = np.minimum(seg, model.rest_length)
        cap = np.full(n, np.inf)
        np.minimum.at(cap, ends[:, 0], seg)
        np.minimum.at(cap, ends[:, 1], seg)
        cap[~np.isfinite(cap)] = 1.0
        self.step_cap = 0.25 * cap
        self.has_planes = bool(np.any(model.plane_normal != 0))


def _packed(model: Model) -> _Packed:
    p = model.extras.get("_packed")
    if p is None:
        p = _Packed(model)
        model.extras["_packed"] = p
    return p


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


def solve(model: Model, *, rest_length=None, modulus=None, loads=None, positions=None,
          state=None, tol: float | None = None, abs_tol: float | None = None,
          max_iter: int = 200_000, method: str = "accelerated", arch: str = "cpu",
          precision: str = "f64", callback=None, callback_every: int = 0) -> Result:
    """Relax one network or a batch to equilibrium.

    Parameters (all optional; B is the batch size, taken from whichever
    override has one, else 1):
      rest_length (B, n_elements) mm and modulus (B, n_elements) MPa, per named
        element in `model.element_names` order;
      loads (B, n_user_nodes or n_nodes, 3) N — replaces the model's loads;
      positions (B, n_user_nodes or n_nodes, 3) mm — starting positions, which
        also place the fixed nodes; particles are interpolated when omitted;
      state: a `Result` or `State` to warm-start from (positions and momentum);
        fixed nodes are then taken from ``positions`` if given;
      tol: relative tolerance on the unbalanced force (default 1e-6 in f64,
        1e-3 in f32) × the largest load of each network; abs_tol in N for
        unloaded networks (default 1e-9 in f64);
      max_iter: sweeps per network; method: 'accelerated' or 'jacobi';
      arch: 'cpu', 'cuda', 'vulkan', 'metal'; precision: 'f64' or 'f32';
      callback(sweep, state, residual, internal_tension): called every ``callback_every`` sweeps
        (e.g. to record the relaxation) — the kernel is launched in chunks.
    Returns a `Result` (numpy arrays with a leading batch axis; `.to_dict(b)`).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose {' or '.join(METHODS)}")
    if not isinstance(max_iter, (int, np.integer)) or max_iter < 0:
        raise ValueError("max_iter must be a non-negative whole number")
    runtime.ensure(arch, precision)
    from .kernels.relax import CPU_GRAIN, relax

    fdt = runtime.float_dtype()
    n, ne = model.n_nodes, model.n_elements
    batch = None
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

    load_arr = nodal(loads, "loads") if loads is not None else None
    pos_arr = nodal(positions, "positions") if positions is not None else None
    if state is not None:
        st = state.state if isinstance(state, Result) else state
        batch = batch or st.positions.shape[0]
    batch = batch or 1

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
    load = full(load_arr, model.loads)
    start = full(None if pos_arr is None else expand_positions(model, pos_arr),
                 model.positions)

    if state is not None:
        if st.positions.shape[1:] != (n, 3) or st.positions.shape[0] not in (1, batch):
            raise ValueError("state does not match the model and batch")
        x = np.broadcast_to(st.positions, (batch, n, 3)).copy()
        vel = np.broadcast_to(st.velocity, (batch, n, 3)).copy()
        kcount = np.broadcast_to(st.momentum_count, (batch,)).astype(np.int32).copy()
        if pos_arr is not None:  # new supports
            x[:, model.fixed] = start[:, model.fixed]
    else:
        x, vel = start, np.zeros_like(start)
        kcount = np.zeros(batch, np.int32)

    prec = "f64" if fdt == np.float64 else "f32"
    rel = DEFAULT_TOL[prec] if tol is None else float(tol)
    absolute = DEFAULT_ABS_TOL[prec] if abs_tol is None else float(abs_tol)
    peak = np.linalg.norm(load, axis=2).max(axis=1)
    tol_b = np.where(peak > 0, rel * peak, absolute)

    pk = _packed(model)
    c = lambda a, dt=fdt: np.ascontiguousarray(a, dtype=dt)
    x, vel, load, rest, stiff = c(x), c(vel), c(load), c(rest), c(stiff)
    plane_n, plane_p = c(model.plane_normal), c(model.plane_point)
    tol_arr = c(tol_b)
    k_axial = c(stiff / rest)
    # Stiffness floor at each node (N/mm): 1e-6 of its elements' axial stiffness.
    k_floor = np.full((batch, n), 1e-12)
    np.add.at(k_floor.T, model.ends[:, 0], 1e-6 * k_axial.T)
    np.add.at(k_floor.T, model.ends[:, 1], 1e-6 * k_axial.T)
    k_floor = c(k_floor)
    E = model.n_internal
    iters = np.zeros(batch, np.int32)
    residual = np.zeros(batch, fdt)
    done = np.zeros(batch, np.int32)
    fe = np.zeros((batch, E, 3), fdt)
    y = np.zeros((batch, n, 3), fdt)
    ke = np.zeros((batch, E, 6), fdt)
    tension = np.zeros((batch, E), fdt)
    force = np.zeros((batch, n, 3), fdt)
    knode = np.zeros((batch, n, 6), fdt)
    cforce = np.zeros((batch, n, 3), fdt)
    cbone = np.full((batch, n), -1, np.int32)
    ct = np.zeros((batch, n), fdt)
    cn = np.zeros((batch, n, 3), fdt)
    momentum = 1 if method == "accelerated" else 0
    chunk = int(callback_every) if callback and callback_every > 0 else max_iter
    remaining = int(max_iter)
    first = True
    inc_sign = c(pk.inc_sign)
    step_cap = c(pk.step_cap)
    bone_r = c(pk.bone_r)
    # padded CPU loop (see kernels/relax.py); huge batches fill the cores anyway
    grain = CPU_GRAIN if runtime.on_cpu() and batch * CPU_GRAIN < 2**31 else 1
    while True:
        this = min(chunk, remaining)
        relax(x, vel, kcount, load, rest, k_axial, k_floor, pk.ends, pk.kind, pk.inc_ptr, pk.inc_elem,
              inc_sign, pk.fixed, plane_n, plane_p, pk.can_contact, pk.bones, bone_r,
              step_cap, tol_arr, iters, residual, done, y, fe, ke, tension, force, knode,
              cforce, cbone, ct, cn, this, ALPHA[method], BETA_MAX, momentum,
              1 if first else 0, CONTACT_EPS[prec], pk.n_bones > 0, pk.has_planes,
              grain)
        first = False
        remaining -= this
        if callback is not None:
            callback(int(iters.max()), State(x.astype(float), vel.astype(float),
                                             kcount.copy()), residual.astype(float),
                     tension.astype(float))
        if remaining <= 0 or done.all():
            break
        if this == 0:
            break
        # The kernel ends each chunk after evaluating (not applying) a step;
        # the next chunk re-evaluates the same state, so nothing is lost.
    return Result(model=model, state=State(x.astype(float), vel.astype(float), kcount),
                  rest_length=rest.astype(float), stiffness=stiff.astype(float),
                  loads=load.astype(float), tension_internal=tension.astype(float),
                  node_force=force.astype(float), contact_force=cforce.astype(float),
                  contact_bone=cbone, iterations=iters.astype(int),
                  residual=residual.astype(float), tolerance=tol_b,
                  converged=done.astype(bool), method=method, precision=prec)

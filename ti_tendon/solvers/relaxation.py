"""The relaxation (paper §II-A) as a solver object: Nesterov-accelerated block
Jacobi with gradient restart (`momentum=True`) or plain damped block Jacobi.

Kernels: the general 3-D kernel (`ti_tendon.kernels.relax`, bones, planes,
particles, topology read at run time) and, for planar models without bones
or particles, the specialised 2-D kernel with the topology baked in at
compile time (`ti_tendon.kernels.planar`): same algorithm, same sweeps,
answers equal to rounding.  The specialised kernel is opt-in
(``kernel="planar"``): on the 5×5 GA lattice (72 links) it is 2.2× cheaper per
sweep than the general kernel, but unrolling the structure costs ~5 s of
tracing in every process and ~60–90 s of compiling the first time on this
2-core CPU (Taichi's offline cache keeps the compiled code), and Newton
(`ti_tendon.solvers.newton`), which ``method="auto"`` picks for such
networks, is 5–12× faster than the general kernel anyway.
"""
from __future__ import annotations

import numpy as np

from .. import runtime
from ..model import STRING, Model
from ..results import Result
from ..state import Params, State
from .common import SolverOptions, contiguous, precision, stiffness_floor

# Step factor and momentum cap of the block-Jacobi relaxation.  The node
# stiffness includes every element's k n nᵀ, so λmax(D⁻¹K) ≤ 2 and a step of
# 1/2 is safe for Nesterov on any network; 0.9 was 1.4× faster on GA lattices
# but diverges on segmented (chain-like) strings.  Jacobi alone is stable to ~1.
ALPHA = {True: 0.5, False: 0.7}
BETA_MAX = 0.9995
STRING_MODELS = ("chain", "path")
# A node within this relative distance of a bone surface touches it (float rounding).
CONTACT_EPS = {"f64": 1e-9, "f32": 2e-6}
# A wrapped segment's straight end of length s adds the geometric stiffness T/s
# to its node's step; s → 0 where a node reaches the tangent point, so s is
# floored at STRAIGHT_FLOOR × the bone's radius.  0.1 (10 T/r) under-estimated
# the stiffness near tangent points ~3× and the step over-shot: a wrap of 80
# segments did not converge in 50,000 sweeps; 0.01 converges it in 542 (0.0001
# made the finger worse: 0 of 12 cases against 2 of 12, both with particle contact).
STRAIGHT_FLOOR = 0.01
KERNELS = ("general", "planar")


def planar_applies(model: Model, params: Params, state: State) -> bool:
    """The specialised 2-D kernel applies: a planar model (no bones, no planes),
    no particles, and every start position and load in the plane z = 0."""
    return (not model.has_bones and not model.has_planes and not model.has_segmented
            and not model.has_toe
            and bool(np.all(state.positions[..., 2] == 0.0))
            and bool(np.all(params.loads[..., 2] == 0.0)))


class Relaxation:
    """The relaxation solver.

    ``momentum``: Nesterov acceleration with restart (True) or plain damped
    block Jacobi (False); ``kernel``: 'general' (default) or 'planar' (the
    specialised 2-D kernel with the topology baked in; see the module);
    ``callback(sweep, state, residual, internal_tension)`` is called every
    ``callback_every`` sweeps (the kernel is then launched in chunks).

    ``string_model`` (issue 10): 'chain' (default) — a segmented string is a
    chain of springs, one per segment, its particles held outside the bones;
    'path' — a segmented string is one element with one tension from its whole
    path length, ``EA/L0 · max(0, L − L0)``, every segment pulling its ends with
    it, and a segment whose chord cuts a bone lies on that bone's surface
    (`ti_tendon.physics.wrapped_segment`: tangent, helix or great circle,
    tangent — the exact shortest path, so the discretisation does not change a
    wrapped string's length; across the rim between a capsule's cylinder and
    an end sphere at the shortest crossing), pressing the bone by the lever
    rule; after every sweep its particles are re-spaced evenly along the path
    (kernels/relax.py `_respace`), which also holds them on it in place of
    contact.  'path' is exact on wraps over single capsules (tests/test_wrap.py)
    but does not yet converge on most of the finger's cases (see the README),
    so it is opt-in.
    """

    def __init__(self, options: SolverOptions = SolverOptions(), *, momentum: bool = True,
                 kernel: str = "general", callback=None, callback_every: int = 0,
                 string_model: str = "chain"):
        if kernel not in KERNELS:
            raise ValueError(f"unknown kernel {kernel!r}; choose {', '.join(KERNELS)}")
        if string_model not in STRING_MODELS:
            raise ValueError(f"unknown string_model {string_model!r}; choose "
                             f"{' or '.join(STRING_MODELS)}")
        self.string_model = string_model
        self.options = options
        self.momentum = bool(momentum)
        self.kernel = kernel
        self.callback = callback
        self.callback_every = int(callback_every)

    @property
    def name(self) -> str:
        return "relax" if self.momentum else "jacobi"

    def solve(self, model: Model, params: Params, state: State) -> Result:
        """Relax the B networks of ``params`` from ``state`` to equilibrium."""
        if self.kernel == "planar":
            if not planar_applies(model, params, state):
                raise ValueError("the planar kernel needs a planar model without bones, "
                                 "planes, particles or toe-law strings, with loads and "
                                 "positions in z = 0")
            if self.callback is not None:
                raise ValueError("callbacks are called by the general kernel only")
            from .planar import relax_planar
            return relax_planar(self, model, params, state)
        return self._solve_general(model, params, state)

    def _solve_general(self, model: Model, params: Params, state: State) -> Result:
        from ..kernels.relax import CPU_GRAIN, relax

        opts = self.options
        batch, n, E = params.batch, model.n_nodes, model.n_internal
        prec = precision()
        tol_b = opts.tolerances(params)
        c = contiguous
        x, vel = c(state.positions).copy(), c(state.velocity).copy()   # never the caller's
        kcount = np.ascontiguousarray(state.momentum_count, np.int32).copy()
        load, rest = c(params.loads), c(params.rest_length)
        plane_n, plane_p = c(model.plane_normal), c(model.plane_point)
        tol_arr = c(tol_b)
        k_axial = c(params.k_axial)
        k_floor = c(stiffness_floor(model, k_axial))
        bones = np.ascontiguousarray(model.bone_nodes.reshape(-1, 2), np.int32)
        bone_r = c(model.bone_radius)
        if not model.has_bones:   # Taichi needs non-empty arrays
            bones, bone_r = np.zeros((1, 2), np.int32), c(np.zeros(1))
        ends = np.ascontiguousarray(model.ends, np.int32)
        kind = np.ascontiguousarray(model.kind, np.int32)
        fixed = model.fixed.astype(np.int32)
        can_contact = model.contact.astype(np.int32)
        iters = np.zeros(batch, np.int32)
        residual = np.zeros(batch, x.dtype)
        done = np.zeros(batch, np.int32)
        fe = np.zeros((batch, E, 3), x.dtype)
        y = np.zeros((batch, n, 3), x.dtype)
        ke = np.zeros((batch, E, 6), x.dtype)
        tension = np.zeros((batch, E), x.dtype)
        force = np.zeros((batch, n, 3), x.dtype)
        knode = np.zeros((batch, n, 6), x.dtype)
        cforce = np.zeros((batch, n, 3), x.dtype)
        # the contact set: up to two bones per node (a crease), their axis
        # parameters, normals (slot k in cn[..., 3k:3k+3]) and contact forces
        cbone = np.full((batch, n, 2), -1, np.int32)
        ct = np.zeros((batch, n, 2), x.dtype)
        cn = np.zeros((batch, n, 6), x.dtype)
        clam = np.zeros((batch, n, 2), x.dtype)
        # one tension per named element: its rest length, and its path length
        owner = np.ascontiguousarray(model.owner, np.int32)
        own_rest = np.zeros((batch, model.n_elements))
        np.add.at(own_rest.T, model.owner, params.rest_length.T)
        own_rest = c(own_rest)
        own_len = np.zeros_like(own_rest)
        # segments that lie on a bone where their chord cuts it: those of segmented strings
        segs = np.array([el.segments for el in model.elements])
        wraps = ((model.kind == STRING) & (segs[model.owner] > 1)).astype(np.int32)
        fe_end = np.zeros((batch, E, 3), x.dtype)
        wrap_bone = np.full((batch, E), -1, np.int32)
        wrap_lever = np.zeros((batch, E), x.dtype)
        seg_len = np.zeros((batch, E), x.dtype)
        ke_end = np.zeros((batch, E, 6), x.dtype)
        straight_a = np.ones((batch, E), x.dtype)
        straight_b = np.ones((batch, E), x.dtype)
        # each named element's internal elements are consecutive (Model): first, count
        seg_count = np.ascontiguousarray(segs, np.int32)
        seg_first = np.ascontiguousarray(np.searchsorted(model.owner, np.arange(model.n_elements)),
                                         np.int32)
        seg_bone = np.full((batch, E), -1, np.int32)
        if self.string_model == "path":
            # a frictionless string's particles are not held by contact but put
            # back on the string's path by the re-spacing after every sweep
            # (kernels/relax.py `_respace`): held on the surface by contact, a
            # particle where a chord meets a wrapped segment was pushed back and
            # forth between the two (a string over a capsule's end: 1 of 6 cases
            # converged with particle contact, 5 of 6 without; a wrap of 80
            # segments: 50,000 sweeps unconverged → 548)
            # (the builder puts every particle after the user nodes)
            can_contact = model.contact.copy()
            can_contact[model.n_user_nodes:] = False
            can_contact = can_contact.astype(np.int32)
        callback = self.callback
        chunk = self.callback_every if callback and self.callback_every > 0 else opts.max_iter
        remaining = int(opts.max_iter)
        first = True
        inc_sign = c(model.incidence_sign)
        step_cap = c(model.step_cap)
        # padded CPU loop (see kernels/relax.py); huge batches fill the cores anyway
        grain = CPU_GRAIN if runtime.on_cpu() and batch * CPU_GRAIN < 2**31 else 1
        while True:
            this = min(chunk, remaining)
            final = this >= remaining
            relax(x, vel, kcount, load, rest, k_axial, k_floor, c(model.toe_strain),
                  c(model.toe_shape), ends, kind, model.incidence_ptr,
                  model.incidence_element, inc_sign, fixed, plane_n, plane_p, can_contact, bones,
                  bone_r, step_cap, tol_arr, iters, residual, done, y, fe, ke, tension, force,
                  knode, cforce, cbone, ct, cn, clam, owner, own_rest, own_len, wraps,
                  fe_end, wrap_bone, wrap_lever, seg_len, ke_end, straight_a, straight_b,
                  seg_first, seg_count, seg_bone, STRAIGHT_FLOOR,
                  self.string_model == "path", this if final else this - 1, 1 if final else 0,
                  ALPHA[self.momentum], BETA_MAX,
                  1 if self.momentum else 0, 1 if first else 0, CONTACT_EPS[prec],
                  model.has_bones, model.has_planes, model.has_toe, grain)
            first = False
            remaining -= this
            if callback is not None:
                callback(int(iters.max()), State(x.astype(float), vel.astype(float),
                                                 kcount.copy(), cbone[..., 0].copy(),
                                                 cbone[..., 1].copy()),
                         residual.astype(float), tension.astype(float))
            if remaining <= 0 or done.all() or this == 0:
                break
            # A chunk that is not the last applies all its `this` sweeps and keeps
            # the momentum: the next launch continues the same trajectory.
        return Result(model=model,
                      state=State(x.astype(float), vel.astype(float), kcount,
                                  cbone[..., 0].copy(), cbone[..., 1].copy()),
                      rest_length=params.rest_length, stiffness=params.stiffness,
                      loads=params.loads, tension_internal=tension.astype(float),
                      node_force=force.astype(float), contact_force=cforce.astype(float),
                      contact_bone=cbone[..., 0].copy(), iterations=iters.astype(int),
                      contact_bone_second=cbone[..., 1].copy(),
                      contact_force_second=(clam[..., 1:2] * cn[..., 3:6]).astype(float),
                      wrap_bone=wrap_bone.copy(), wrap_force=(fe + fe_end).astype(float),
                      residual=residual.astype(float), tolerance=tol_b,
                      converged=done.astype(bool), method=self.name, precision=prec)

"""The relaxation (paper §II-A) as a solver object: Nesterov-accelerated block
Jacobi with gradient restart (`momentum=True`) or plain damped block Jacobi.

Kernels: the general 3-D kernel (`ti_tendon.kernels.relax`, bones, planes,
particles, topology read at run time) and, for planar models without bones
or particles, the specialised 2-D kernel with the topology baked in at
compile time (`ti_tendon.kernels.planar`): same algorithm, same sweeps,
answers equal to rounding.  The specialised kernel is opt-in
(``kernel="planar"``): on the 5×5 GA lattice (72 links) it is 2.2× cheaper per
sweep than the general kernel, but unrolling the structure costs ~5 s of
tracing in every process and ~32 s in all the first time on this
2-core CPU (Taichi's offline cache keeps the compiled code), and Newton
(`ti_tendon.solvers.newton`), which ``method="auto"`` picks for such
networks, is 5–12× faster than the general kernel anyway.
"""
from __future__ import annotations

import numpy as np

from .. import runtime
from ..model import STRING, Model
from ..results import Result
from ..kernels.paths import MAX_BRIDGES, PIECE_SLOTS
from ..paths import crease_balance, joint_crease
from ..state import Params, State
from .common import ALPHA, BETA_MAX, SolverOptions, contiguous, precision, stiffness_floor
from .launch import QUICK_COMPILE, DeviceArrays, bind

STRING_MODELS = ("exact", "chain")
# On a GPU, exact strings' sweeps read back whether every network is done this often
DONE_EVERY = 16
# Inner iterations of each string's path per sweep (kernels/paths.py): a warm
# path needs one (an evaluation); a cold one converges over the first sweeps.
PATH_ITER = 8
# A node within this relative distance of a bone surface touches it (float rounding).
CONTACT_EPS = {"f64": 1e-9, "f32": 2e-6}
# With exact strings a node can hover: a junction whose strings leave it along
# a bone is pulled back by Σ T·sqrt(2δ/r) at a height δ, so a pull-off F
# balances at δ = r/2 (F/ΣT)² — 6e-9 mm for 0.005 N against 100 N, inside the
# 1e-9 × r above, where the node was snapped onto the surface and the 0.005 N
# stayed unbalanced (a finger network never converged).  So exact strings take
# the smallest tolerance that stays ~100× above the rounding of a distance from
# an axis (~1e-13 mm at finger scale), which resolves F down to ~1e-4 N.
CONTACT_EPS_EXACT = {"f64": 1e-12, "f32": 2e-6}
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
            and not model.nonlinear_law
            and bool(np.all(state.positions[..., 2] == 0.0))
            and bool(np.all(params.loads[..., 2] == 0.0)))


def default_string_model() -> str:
    """The string model a `Relaxation` uses unless told: ``TI_TENDON_STRINGS``
    in the environment ('exact' or 'chain'), else 'exact'."""
    import os
    name = os.environ.get("TI_TENDON_STRINGS", "") or "exact"
    if name not in STRING_MODELS:
        raise ValueError(f"TI_TENDON_STRINGS={name!r}: choose one of {', '.join(STRING_MODELS)}")
    return name


def string_step_cap(model: Model, radii: np.ndarray) -> np.ndarray:
    """(N,) mm: the largest relaxation step of each node with exact strings, a
    quarter of its shortest named element (initial chord or rest length); a
    string's segments are samples of its path, so they do not limit the step.
    ``radii``: (B, n_bones) mm, the bone radii of the batch."""
    cap = np.full(model.n_nodes, np.inf)
    for el, path in zip(model.elements, model.paths):
        a, b = path[0], path[-1]
        length = min(float(np.linalg.norm(model.positions[b] - model.positions[a])),
                     el.rest_length)
        cap[a] = min(cap[a], length)
        cap[b] = min(cap[b], length)
    cap[~np.isfinite(cap)] = 1.0
    cap = 0.25 * cap
    if model.has_bones:
        # a string's side of a bone is the side its chord passes: a node of a
        # string moving by more than a bone's radius in one sweep could carry the
        # path across to the other side (the wrap model's free end swung under
        # its bone with a step of 20 mm); a quarter of the smallest radius keeps
        # it on its side
        strings = np.zeros(model.n_nodes, bool)
        for el, path in zip(model.elements, model.paths):
            if el.kind == STRING:
                strings[[path[0], path[-1]]] = True
        cap[strings] = np.minimum(cap[strings], 0.25 * float(radii.min()))
    return cap


def default_step_cap(model: Model, radii: np.ndarray, exact: bool) -> np.ndarray:
    """(N,) mm: a network's relaxation step caps unless given — `string_step_cap`
    with exact strings (``exact``) over bones, else the model's own
    (`Model.step_cap`)."""
    return string_step_cap(model, radii) if exact and model.has_bones else model.step_cap


def place_particles(model: Model, radii, x, seg_first, seg_count, str_nodes, bridge_n, bridge_x,
                    pc_n, pc_len, pc_bone, stick, pc_rim, pc_straight, pc_dir,
                    pc_start, y) -> None:
    """Put every string's particles (the nodes between its segments) evenly by
    length on its path, in place in x (B, N, 3): with exact strings they are
    samples of the path (what a result reports and draws), not unknowns.
    ``radii``: (B, n_bones) mm; the kernel's last evaluation of each piece
    (`kernels.paths`' scratch): ``pc_rim`` its rim crossing (angle, rim),
    ``pc_straight`` its straight ends (mm), ``pc_dir`` the directions it leaves
    its ends in, ``pc_start`` where it started (mm; the chain's pieces, from
    A through the bridge points), at the nodes' evaluation point ``y``
    (B, N, 3): where the piece's ends are those now, its wrap is solved
    (`wrapping.solved_wrap_points`); else (a bridge point or an end node moved
    after the evaluation) it is found again from the crossing
    (`wrapping.bone_wrap_points`)."""
    from ..wrapping import bone_wrap_points, solved_wrap_points
    for k, el in enumerate(model.elements):
        if el.kind != STRING or seg_count[k] < 2:
            continue
        e0, n_seg = seg_first[k], seg_count[k]
        nodes = model.ends[e0:e0 + n_seg - 1, 1]
        steps = np.arange(1, n_seg)
        for b in range(x.shape[0]):
            n = int(pc_n[b, k])
            chain = ([x[b, str_nodes[k, 0]]] + list(bridge_x[b, k, :int(bridge_n[b, k])][:n])
                     + [x[b, str_nodes[k, 1]]])
            lengths = pc_len[b, k, :n + 1]
            if len(chain) != n + 2:   # the path changed shape after its last evaluation
                chain = [chain[0], chain[-1]]
                n, lengths = 0, [float(np.linalg.norm(chain[1] - chain[0]))]
            ends = np.cumsum(lengths)
            s_along = ends[-1] * steps / n_seg
            piece = np.minimum(np.searchsorted(ends, s_along), n)
            before = np.where(piece > 0, ends[piece - 1], 0.0)
            frac = np.clip((s_along - before) / np.maximum(np.asarray(lengths)[piece], 1e-30),
                           0.0, 1.0)
            for j in range(n + 1):        # one wrap per piece, all its particles
                on = piece == j
                if not on.any():
                    continue
                p, q, c = chain[j], chain[j + 1], int(pc_bone[b, k, j])
                if c >= 0 and n == int(pc_n[b, k]):
                    a, z = model.bone_nodes[c]
                    crossing = (float(pc_rim[b, k, j, 0]), int(pc_rim[b, k, j, 1]))
                    side, kind = int(stick[b, k, j, 1]), int(model.bone_kind[c])
                    q_then = pc_start[b, k, j + 1] if j < n else y[b, str_nodes[k, 1]]
                    if np.array_equal(pc_start[b, k, j], p) and np.array_equal(q_then, q):
                        solved = (float(lengths[j]), float(pc_straight[b, k, j, 0]),
                                  pc_dir[b, k, j, :3],
                                  float(pc_straight[b, k, j, 1]), pc_dir[b, k, j, 3:], crossing)
                        x[b, nodes[on]] = solved_wrap_points(
                            p, q, x[b, a], x[b, z], radii[b, c], frac[on], solved, side, kind)
                    else:
                        x[b, nodes[on]] = bone_wrap_points(
                            p, q, x[b, a], x[b, z], radii[b, c], frac[on], side, kind, crossing)
                else:
                    x[b, nodes[on]] = p + frac[on, None] * (q - p)


def bone_press(model: Model, tension, seg_first, pc_n, pc_bone, pc_dir, x, radii, stick,
               bridge_x) -> np.ndarray:
    """(B, n_bones, 3) N: the force the strings press onto each bone, summed over
    the wrapped pieces of every string, −T (dir_p + dir_q) per piece (exact: the
    pressure of a frictionless wrap integrates to it), and over the bridge
    points held on a crease, T (d₁ + d₂) split on the two bones' normals
    (`ti_tendon.kernels.strings.crease_pressure`)."""
    batch = tension.shape[0]
    out = np.zeros((batch, len(model.bone_names), 3))
    joints = model.bone_joints
    for k, el in enumerate(model.elements):
        if el.kind != STRING:
            continue
        t = tension[:, seg_first[k]]
        for j in range(MAX_BRIDGES + 1):
            bones = pc_bone[:, k, j]
            hit = (bones >= 0) & (j <= pc_n[:, k])
            push = -(t[:, None] * (pc_dir[:, k, j, :3] + pc_dir[:, k, j, 3:]))
            np.add.at(out, (np.nonzero(hit)[0], bones[hit]), push[hit])
        for b, j in zip(*np.nonzero((stick[:, k, 1:, 2] >= 0)
                                    & (np.arange(1, MAX_BRIDGES + 1) <= pc_n[:, k, None]))):
            cr = joint_crease(x[b], model.bone_nodes, radii[b], joints[stick[b, k, j + 1, 2]])
            if cr is None:
                continue
            X = bridge_x[b, k, j]
            _, c_big, c_small = crease_balance(X, cr, pc_dir[b, k, j, 3:], pc_dir[b, k, j + 1, :3])
            out[b, cr[0]] += t[b] * c_big * (X - cr[2]) / cr[6]
            out[b, cr[1]] += t[b] * c_small * (X - cr[3]) / cr[5]
    return out


class Relaxation:
    """The relaxation solver.

    ``momentum``: Nesterov acceleration with restart (True) or plain damped
    block Jacobi (False); ``kernel``: 'general' (default) or 'planar' (the
    specialised 2-D kernel with the topology baked in; see the module);
    ``callback(sweep, state, residual, internal_tension)`` is called every
    ``callback_every`` sweeps (the kernel is then launched in chunks).

    ``string_model``: 'exact' (the default, `default_string_model`; issue 19)
    — every string is one element with one
    tension T = law(L), L the length of its locally shortest path over the
    bones (`ti_tendon.kernels.paths`: straight pieces and exact wraps round
    single capsules joined by bridge points, solved per string, warm-started,
    each sweep), pulling its two end nodes along the path's tangents there;
    its particles are samples of the path, not unknowns, so ``segments`` does
    not change the answer.  'chain' (the legacy model, ``TI_TENDON_STRINGS=chain``)
    — a segmented string is a chain of springs, one per segment, its particles
    held outside the bones: the tension changes along a wrap (2.4 % at 24
    segments on the single wrap, 26 % at 8) and a particle can sit inside a
    joint's sphere.  A model without bones has straight strings and is
    solved by the chain kernel either way (the same equilibrium; it compiles
    faster and keeps the GA lattices' speed).  Exact strings run the sweep as
    three kernels (`ti_tendon.kernels.relax`: a small model compiles and
    solves cold in 23 s on a 2-core machine, with the fused kernel 43 s).
    With exact strings the sensitivity study's 276 networks all converge, and
    every case of `study robustness --samples 64` (docs/engine.md: bridge
    points held on the concave crease between two bones).  Known limit: a
    sweep costs ~0.5 ms per draped finger against ~25 µs with the chain, and
    the exact kernels' first compile is ~2–3× the chain's.
    """

    def __init__(self, options: SolverOptions = SolverOptions(), *, momentum: bool = True,
                 kernel: str = "general", callback=None, callback_every: int = 0,
                 string_model: str | None = None):
        if kernel not in KERNELS:
            raise ValueError(f"unknown kernel {kernel!r}; choose {', '.join(KERNELS)}")
        if string_model is None:
            string_model = default_string_model()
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
        runtime.started()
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
        from ..kernels.relax import CPU_GRAIN

        opts = self.options
        prec = precision()
        tol_b = opts.tolerances(params)
        # exact strings (issue 19): each named string one element from its first
        # node to its last, its path's bridge points in the state (warm start);
        # its particles (``segments``) are samples of the path, not unknowns
        # (without bones every string is straight: the chain kernel's answer)
        exact = self.string_model == "exact" and model.has_bones
        radii = params.radii(model)
        m = model_arrays(model, exact)
        p = param_arrays(model, params, tol_b, radii, exact)
        s = state_arrays(model, state, exact)
        w = scratch_arrays(model, params, m["strs"][:, 0], s["x"].dtype, exact)
        callback = self.callback
        chunk = self.callback_every if callback and self.callback_every > 0 else opts.max_iter
        remaining = int(opts.max_iter)
        first = True
        # padded CPU loop (see kernels/relax.py); huge batches fill the cores anyway
        grain = CPU_GRAIN if runtime.on_cpu() and params.batch * CPU_GRAIN < 2**31 else 1
        contact_eps = (CONTACT_EPS_EXACT if exact else CONTACT_EPS)[prec]
        launch = (self._staged if exact else self._fused)(model, (m, p, s, w), contact_eps,
                                                          grain)
        while True:
            this = min(chunk, remaining)
            final = this >= remaining
            launch(this if final else this - 1, 1 if final else 0, 1 if first else 0)
            first = False
            remaining -= this
            if callback is not None:
                callback(int(s["iters"].max()), _state_of(s, exact=False),
                         s["residual"].astype(float), w["tension"].astype(float))
            if remaining <= 0 or s["done"].all() or this == 0:
                break
            # A chunk that is not the last applies all its `this` sweeps and keeps
            # the momentum: the next launch continues the same trajectory.
        return self._result(model, params, m, s, w, tol_b, radii, exact, prec)

    def _fused(self, model: Model, arrays: tuple, contact_eps: float, grain: int):
        """The launcher of the chain string model's sweeps 0 … ``max_iter``: one
        launch of `ti_tendon.kernels.relax.relax` (the loop runs on the device).
        ``arrays``: the (model, param, state, scratch) dicts."""
        from ..kernels.relax import relax

        packs = _packs(arrays)

        def launch(max_iter: int, final: int, init_contacts: int):
            relax(*packs, max_iter, final, ALPHA[self.momentum], BETA_MAX,
                  1 if self.momentum else 0, init_contacts, contact_eps, model.has_bones,
                  model.has_planes, model.nonlinear_law, grain)
        return launch

    def _staged(self, model: Model, arrays: tuple, contact_eps: float, grain: int):
        """The launcher of exact strings' sweeps 0 … ``max_iter``: three kernels a
        sweep (`sweep_open`, `sweep_paths`, `sweep_close`: see kernels/relax.py),
        until every network is done — the same sweeps as one fused launch (the
        stop rule and the counters are the device's, kept between stages in the
        state arrays).  ``arrays``: the (model, param, state, scratch) dicts.
        On the CPU each kernel's arguments are bound at its first launch
        (`ti_tendon.solvers.launch`); elsewhere the arrays are mirrored on the
        device once, the launches are Taichi's own, whether all networks are
        done is read every `DONE_EVERY` sweeps (later sweeps of a done network
        do nothing), and the state and scratch come back after each launch."""
        from ..kernels.relax import sweep_close, sweep_open, sweep_paths

        mirror = None if runtime.on_cpu() else DeviceArrays(*arrays)
        packs = _packs(mirror.device if mirror else arrays)
        done = arrays[2]["done"]
        # The light stages compile at Taichi's opt_level 0 (`QUICK_COMPILE`):
        # `study sensitivity --no-rerun` cold 32.7 → 29.4 s, warm unchanged
        # (19.4 s; the two run ~3 s of its ~13 s in kernels), tensions within
        # 3.4e-4 N.  Not `sweep_paths`: at level 0 its compile is ~2 s shorter
        # but it runs 17 % slower (solving 9.6 → 11.2 s), and one bistable
        # flexed case lands in its other equilibrium.  (Taichi's
        # `advanced_optimization` off for the two instead: no faster, and
        # tensions up to 5.5e-3 N off.)
        stage_open = bind(sweep_open, (*packs, 0, BETA_MAX, 1 if self.momentum else 0,
                                       contact_eps, grain), ("init_contacts",), QUICK_COMPILE)
        stage_paths = bind(sweep_paths, (*packs, STRAIGHT_FLOOR, PATH_ITER, model.nonlinear_law,
                                         grain), ())
        stage_close = bind(sweep_close, (*packs, 0, 0, 0, ALPHA[self.momentum], contact_eps,
                                         model.has_planes, model.nonlinear_law, grain),
                           ("it", "max_iter", "final"), QUICK_COMPILE)

        def launch(max_iter: int, final: int, init_contacts: int):
            for it in range(max_iter + 1):
                stage_open(init_contacts=init_contacts if it == 0 else 0)
                stage_paths()
                stage_close(it=it, max_iter=max_iter, final=final)
                if mirror is None:
                    if done.all():
                        break
                elif it % DONE_EVERY == DONE_EVERY - 1 and mirror.done(2, "done"):
                    break
            if mirror is not None:
                mirror.pull(2, 3)
        return launch

    def _result(self, model: Model, params: Params, m: dict, s: dict, w: dict, tol_b,
                radii, exact: bool, prec: str) -> Result:
        """The `Result` of a relaxation from its kernel's final arrays."""
        strs = m["strs"]
        press = None
        if exact and model.has_segmented:
            place_particles(model, radii, s["x"], strs[:, 0], strs[:, 1], strs[:, 2:],
                            s["bridge_n"], s["bridge_x"], w["pc_n"], w["pc_num"][..., 0],
                            w["pc_int"][..., 0], s["stick"], w["pc_num"][..., 4:6],
                            w["pc_num"][..., 2:4], w["pc_dir"], w["pc_num"][..., 6:9], w["y"])
        if exact:
            press = bone_press(model, w["tension"], strs[:, 0], w["pc_n"], w["pc_int"][..., 0],
                               w["pc_dir"], s["x"], radii, s["stick"], s["bridge_x"])
        cbone, cn, clam = s["contact_bone"], s["contact_n"], s["contact_lam"]
        return Result(model=model, state=_state_of(s, exact),
                      rest_length=params.rest_length, stiffness=params.stiffness,
                      loads=params.loads, tension_internal=w["tension"].astype(float),
                      node_force=w["force"].astype(float),
                      contact_force=w["contact_force"].astype(float),
                      contact_bone=cbone[..., 0].copy(), iterations=s["iters"].astype(int),
                      contact_bone_second=cbone[..., 1].copy(),
                      contact_force_second=(clam[..., 1:2] * cn[..., 3:6]).astype(float),
                      string_length=w["own"][..., 2].astype(float) if exact else None,
                      bone_press=press, bone_radius=params.bone_radius,
                      residual=s["residual"].astype(float), tolerance=tol_b,
                      converged=s["done"].astype(bool), method=self.name, precision=prec)


def _packs(arrays: tuple) -> tuple:
    """The kernels' four argument packs (`ti_tendon.kernels.relax`) of the
    (model, param, state, scratch) array dicts."""
    from ..kernels.relax import ModelArrays, ParamArrays, Scratch, StateArrays

    return tuple(pack(**d) for pack, d in zip((ModelArrays, ParamArrays, StateArrays, Scratch),
                                              arrays))


def _state_of(s: dict, exact: bool) -> State:
    """The `State` in the kernel's state arrays ``s`` (copies, float64)."""
    cbone = s["contact_bone"]
    return State(s["x"].astype(float), s["v"].astype(float), s["kcount"].copy(),
                 cbone[..., 0].copy(), cbone[..., 1].copy(),
                 *((s["bridge_n"].copy(), s["bridge_x"].astype(float), s["stick"].copy())
                   if exact else ()))


def model_arrays(model: Model, exact: bool) -> dict:
    """The `Model`'s arrays as the relaxation kernel reads them
    (`ti_tendon.kernels.relax.ModelArrays`).  ``strs`` per named string: its
    first internal element, its number of segments and its two end nodes."""
    c = contiguous
    # bones (n_bones, 3): the end nodes and the kind (`ti_tendon.physics.SHAPES`)
    bones = np.ascontiguousarray(np.column_stack([model.bone_nodes.reshape(-1, 2),
                                                  model.bone_kind]), np.int32)
    if not model.has_bones:   # Taichi needs non-empty arrays
        bones = np.zeros((1, 3), np.int32)
    seg_count = [el.segments for el in model.elements]
    seg_first = np.searchsorted(model.owner, np.arange(model.n_elements))
    str_nodes = [[p[0], p[-1]] for p in model.paths]
    fixed = model.fixed.astype(np.int32)
    can_contact = model.contact.astype(np.int32)
    if exact and model.n_nodes > model.n_user_nodes:
        # the particles are placed on the path, never stepped or held by contact
        # (the builder puts every particle after the user nodes)
        fixed[model.n_user_nodes:] = 1
        can_contact[model.n_user_nodes:] = 0
    return dict(ends=np.ascontiguousarray(model.ends, np.int32),
                kind=np.ascontiguousarray(model.kind, np.int32),
                law=np.ascontiguousarray(model.law, np.int32), law_params=c(model.law_params),
                inc_ptr=model.incidence_ptr, inc_elem=model.incidence_element,
                inc_sign=c(model.incidence_sign), fixed=fixed,
                plane_n=c(model.plane_normal), plane_p=c(model.plane_point),
                can_contact=can_contact, bones=bones, joints=model.bone_joints,
                strs=np.ascontiguousarray(np.column_stack([seg_first, seg_count, str_nodes]),
                                          np.int32))


def param_arrays(model: Model, params: Params, tol_b, radii, exact: bool) -> dict:
    """Per-network parameters as the kernel reads them
    (`ti_tendon.kernels.relax.ParamArrays`): loads (N), rest lengths (mm), EA/L0
    and the stiffness floor (N/mm), bone radii and step caps (mm), tolerances (N)."""
    c = contiguous
    k_axial = c(params.k_axial)
    bone_r = c(radii) if model.has_bones else c(np.zeros((params.batch, 1)))
    step_cap = params.caps(default_step_cap(model, radii, exact))
    return dict(load=c(params.loads), rest=c(params.rest_length), k_axial=k_axial,
                k_floor=c(stiffness_floor(model, k_axial)), bone_r=bone_r,
                step_cap=c(step_cap), tol=c(tol_b))


def state_arrays(model: Model, state: State, exact: bool) -> dict:
    """What a warm start keeps, as the kernel reads and writes it
    (`ti_tendon.kernels.relax.StateArrays`; copies, never the caller's), and
    the per-network outcome (sweeps, residual, done).  The contact set: up to
    two bones per node (a crease), their axis parameters, normals (slot k in
    ``contact_n[..., 3k:3k+3]``) and contact forces."""
    c = contiguous
    x = c(state.positions).copy()
    batch, n = x.shape[:2]
    sb = model.n_elements if exact else 1
    warm = state if exact else State.at(x[:1])   # (a chain solve reads no path)
    bridge_n, bridge_x = warm.bridges(batch if exact else 1, sb, MAX_BRIDGES)
    return dict(x=x, v=c(state.velocity).copy(),
                kcount=np.ascontiguousarray(state.momentum_count, np.int32).copy(),
                iters=np.zeros(batch, np.int32), residual=np.zeros(batch, x.dtype),
                done=np.zeros(batch, np.int32),
                contact_bone=np.full((batch, n, 2), -1, np.int32),
                contact_t=np.zeros((batch, n, 2), x.dtype),
                contact_n=np.zeros((batch, n, 6), x.dtype),
                contact_lam=np.zeros((batch, n, 2), x.dtype),
                bridge_x=c(bridge_x), bridge_n=bridge_n.astype(np.int32),
                stick=warm.path_sticks(batch if exact else 1, sb, MAX_BRIDGES))


def scratch_arrays(model: Model, params: Params, seg_first, dtype, exact: bool) -> dict:
    """The sweep's working arrays (`ti_tendon.kernels.relax.Scratch`);
    ``seg_first``: each named string's first internal element (`model_arrays`).  The
    exact-string arrays are read only by the exact kernel (compile-time
    branches): a chain solve gets one-element placeholders (Taichi needs an
    array per argument; the piece scratch alone is ~0.5 GB for 2,000 lattices)."""
    batch, n, E, ns = params.batch, model.n_nodes, model.n_internal, model.n_elements
    bb, sb, eb = (batch, ns, E) if exact else (1, 1, 1)
    own_rest = np.zeros((batch, ns))
    np.add.at(own_rest.T, model.owner, params.rest_length.T)
    # per named string: rest length (mm), EA/L0 (N/mm) and its path length (mm)
    own = contiguous(np.stack([own_rest, params.stiffness[:, seg_first] / own_rest,
                               np.zeros_like(own_rest)], axis=-1)[:bb, :sb])
    pc_int = np.zeros((bb, sb, PIECE_SLOTS, 2), np.int32)
    pc_int[..., 0] = -1
    zeros = lambda *shape: np.zeros(shape, dtype)   # noqa: E731
    return dict(y=zeros(batch, n, 3), fe=zeros(batch, E, 3), ke=zeros(batch, E, 6),
                fe_end=zeros(bb, eb, 3), ke_end=zeros(bb, eb, 6), tension=zeros(batch, E),
                force=zeros(batch, n, 3), knode=zeros(batch, n, 6),
                contact_force=zeros(batch, n, 3), own=own,
                trial=zeros(bb, sb, MAX_BRIDGES, 9),   # line search: base, step, kind, state
                # the piece scratch (kernels/paths.py): length, lever, straight ends,
                # rim crossing (angle, rim: 0 = `RIM_NONE`, so a solve's first
                # crossing search is a full one); bone, side; the directions each
                # piece leaves its two ends in
                pc_int=pc_int, pc_n=np.zeros((bb, sb), np.int32),
                pc_num=zeros(bb, sb, PIECE_SLOTS, 9), pc_dir=zeros(bb, sb, PIECE_SLOTS, 6),
                path_res=zeros(bb, sb),
                # each bone's axis (the row after the last — a model without bones
                # has one placeholder, `model_arrays` — the bones' drift, mm) and
                # each node's skin (point, clearance, drift, contact set; -1: none
                # yet), see kernels/placement.py `bone_axes` and `place`
                axis=zeros(batch, max(len(model.bone_radius), 1) + 1, 8),
                skin=np.full((batch, n, 7), -1.0, dtype))

"""Taichi kernels of the relaxation: element pass, node pass, bone contact.

Layout: one thread per network (the outer ``for b`` is the only parallel loop),
with the iteration loop inside the kernel, so convergence is decided on the
device per network with no host round trip.  Inside a thread the two passes
of the paper's relaxation run in turn:

1. element pass — for every element: length, tension (tension-only for
   strings; two-sided for rods and bones), its force on its end nodes and its
   stiffness block ``k n nᵀ + T/L (I − n nᵀ)`` (material + geometric), stored
   per element;
2. node pass — every node *gathers* (CSR incidence, no atomics) the forces and
   stiffness blocks of its elements, frictionless contact removes the part of
   the force that pushes into a bone (and hands it to the bone's end nodes by
   the lever rule), and the node is displaced by its own 3×3 stiffness
   (block Jacobi), then held to its constraint (plane, capsule surfaces).

Acceleration: Nesterov's method on the block-Jacobi step — forces are
evaluated at the extrapolated point y = x + β_k v with β_k = k/(k+3) (capped),
and the momentum counter is reset whenever the unbalanced force opposes the
motion (the "gradient restart" of O'Donoghue & Candès, akin to kinetic-energy
damping in dynamic relaxation).  With ``momentum = 0`` the same kernel is plain
damped block Jacobi (the baseline).  Safeguards: every string keeps its
material stiffness k n nᵀ in the step even when slack (so the preconditioned
operator has λmax ≤ 2 and no slack↔taut limit cycles), a per-node cap on the
step and on the momentum, a stiffness floor at nodes with nothing taut around
them, and the restart itself.

Contact (frictionless, unilateral): an active set per node of up to two bones,
kept in the `State` so a warm start keeps it; the contact forces of `contact`
come from a 2-variable NNLS; the geometry — the point put back on its surface
or crease, the skin — is `ti_tendon.kernels.placement`.

Scratch arrays hold, when the kernel returns, the quantities of the last
evaluated state: tension per element, gathered force per node (elements +
load + contact shares on bone ends) and the contact force per node.

The sweep in stages (issue 19), each a ``ti.func`` named for what it computes
and composed like MuJoCo's engine stages: `open_sweep` (`extrapolate`, the
bones' axes, `slide_onto_bones`), the exact strings' `string_path`
(`ti_tendon.kernels.strings`), `close_sweep` (`element_forces`, `gather`,
`bone_pressure`, `contact`, `step`, `path_residual`) and `stop` (the stop
rule, written once); the bone geometry is `kernels/placement.py`.  The chain
string model runs them all in one kernel, `relax`, the sweep loop on the
device; exact strings run them as three kernels a sweep (`sweep_open`,
`sweep_paths`, `sweep_close`), launched by the solver, because the fused
kernel took ~2× as long to compile (the note above `sweep_open`).
The arrays travel in four argument packs, declared once here: `ModelArrays`
(the `Model`'s fixed arrays), `ParamArrays` (per-network parameters),
`StateArrays` (what a warm start keeps) and `Scratch` (the sweep's working
arrays; the solver reads its last values).  Each pack member
keeps the name of the array it carries (``ti_tendon.solvers.relaxation``
builds them).
"""
import taichi as ti

CPU_GRAIN = 512  # see `relax`

from .access import get3, get3s, get6, set3
from .contact import contact_forces
from .node import (capped, converged, momentum_count, nesterov_beta, project_to_plane,
                   restrict_to_plane, tangential)
from .physics import (STRING, XX, YY, ZZ,
                      element_stiffness, element_tension,
                      element_tension_and_stiffness, law_params_at, lever_weights,
                      solve_sym3, unpack_sym3, vec3)
from .placement import bone_axes, place
from .strings import bone_pressure, crease_pressure, path_residual, string_path

mat3 = ti.math.mat3

_array = ti.types.ndarray()
# the Model's fixed arrays: element ends, kinds and laws (kind, parameters); the node-element
# incidence (CSR); supports; bones (node pairs) and the pairs that share a node
# (`joints`: bone, bone, node); each named string's first internal element, its
# count and end nodes (`strs`)
ModelArrays = ti.types.argpack(
    ends=_array, kind=_array, law=_array, law_params=_array, inc_ptr=_array,
    inc_elem=_array, inc_sign=_array, fixed=_array, plane_n=_array, plane_p=_array,
    can_contact=_array, bones=_array, joints=_array, strs=_array)
# per network: loads (N), rest lengths (mm), EA/L0 and the stiffness floor (N/mm),
# bone radii and step caps (mm), tolerances (N)
ParamArrays = ti.types.argpack(
    load=_array, rest=_array, k_axial=_array, k_floor=_array, bone_r=_array,
    step_cap=_array, tol=_array)
# what a warm start keeps: positions, velocities, momentum counters, contact sets,
# the exact strings' bridge points and held sides; and the per-network outcome
StateArrays = ti.types.argpack(
    x=_array, v=_array, kcount=_array, iters=_array, residual=_array, done=_array,
    contact_bone=_array, contact_t=_array, contact_n=_array, contact_lam=_array,
    bridge_x=_array, bridge_n=_array, stick=_array)
# the sweep's working arrays: the evaluation point, element forces and stiffness
# (at an element's first node; `fe_end`/`ke_end` at an exact string's last),
# tensions, gathered node forces and stiffness, contact forces, and the exact
# strings' own (rest, EA/L0, length), line-search trials and piece scratch
Scratch = ti.types.argpack(
    y=_array, fe=_array, ke=_array, fe_end=_array, ke_end=_array, tension=_array,
    force=_array, knode=_array, contact_force=_array, own=_array, trial=_array,
    pc_int=_array, pc_n=_array, pc_num=_array, pc_dir=_array, path_res=_array,
    axis=_array, skin=_array)


@ti.func
def start_contacts(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
                   contact_eps, drift):
    """A warm start's contact set: the bones each node touches now."""
    for i in range(s.x.shape[1]):
        s.contact_bone[b, i, 0] = -1
        s.contact_bone[b, i, 1] = -1
        if m.can_contact[i] != 0:
            q = place(s.x, w, b, i, get3(s.x, b, i), -1, -1, m.bones, p.bone_r, m.bones.shape[0],
                       s.contact_bone, s.contact_t, s.contact_n, contact_eps, drift)
            set3(s.x, b, i, q)


@ti.func
def extrapolate(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
                beta):
    """The evaluation point y = x + β v (Nesterov), momentum capped like the step."""
    for i in range(s.x.shape[1]):
        q = get3(s.x, b, i)
        if m.fixed[i] == 0:
            # x and v lie in a node's plane: so does y.  Momentum is capped like
            # the step, so no node runs away (mechanisms)
            q += capped(beta * get3(s.v, b, i), p.step_cap[b, i])
        set3(w.y, b, i, q)


@ti.func
def slide_onto_bones(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(),
                     b, contact_eps, drift):
    """A node touching a bone at x is extrapolated along its surface (or crease)
    (after every y is set: bone ends move too; `bone_axes` at y first)."""
    for i in range(s.x.shape[1]):
        if m.fixed[i] == 0 and m.can_contact[i] != 0:
            q = place(w.y, w, b, i, get3(w.y, b, i), s.contact_bone[b, i, 0],
                       s.contact_bone[b, i, 1], m.bones, p.bone_r, m.bones.shape[0],
                       s.contact_bone, s.contact_t, s.contact_n, contact_eps, drift)
            set3(w.y, b, i, q)


@ti.func
def element_forces(m: ti.template(), p: ti.template(), w: ti.template(), b,
                   exact_strings: ti.template(), nonlinear_law: ti.template()):
    """Each straight element's tension (tension-only for strings; two-sided for
    rods and bones), its force on its first node and its stiffness block."""
    for e in range(m.ends.shape[0]):
        if not (exact_strings and m.kind[e] == STRING):
            d = get3(w.y, b, m.ends[e, 1]) - get3(w.y, b, m.ends[e, 0])
            length = d.norm()
            n = d / ti.max(length, 1e-30)
            k = p.k_axial[b, e]
            t = 0.0
            dt = k
            if ti.static(nonlinear_law):
                t, dt = element_tension_and_stiffness(length, p.rest[b, e], k,
                                                      m.kind[e] == STRING, m.law[e],
                                                      law_params_at(m.law_params, e))
            else:
                t = element_tension(length, p.rest[b, e], k, m.kind[e] == STRING)
            w.tension[b, e] = t
            set3(w.fe, b, e, t * n)
            # the step's stiffness; a slack string keeps its material part
            # (slack_scale 1): no over-shoot when it tightens, no slack↔taut
            # limit cycles
            kb = element_stiffness(n, ti.max(length, 1e-30), t, dt, t <= 0.0, 1.0, True)
            for c in ti.static(range(6)):
                w.ke[b, e, c] = kb[c]
            if ti.static(exact_strings):
                set3(w.fe_end, b, e, -t * n)
                for c in ti.static(range(6)):
                    w.ke_end[b, e, c] = kb[c]


@ti.func
def gather(m: ti.template(), p: ti.template(), w: ti.template(), b,
           exact_strings: ti.template()):
    """Each node gathers (CSR, no atomics) its load and its elements' forces and
    stiffness blocks, plus the stiffness floor."""
    for i in range(w.y.shape[1]):
        f = get3(p.load, b, i)
        kk = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        for j in range(m.inc_ptr[i], m.inc_ptr[i + 1]):
            e = m.inc_elem[j]
            if ti.static(exact_strings):
                if m.inc_sign[j] > 0.0:
                    f += get3(w.fe, b, e)
                    kk += get6(w.ke, b, e)
                else:
                    f += get3(w.fe_end, b, e)
                    kk += get6(w.ke_end, b, e)
            else:
                f += m.inc_sign[j] * get3(w.fe, b, e)
                kk += get6(w.ke, b, e)
        for c in ti.static((XX, YY, ZZ)):  # a node with nothing taut around it
            kk[c] += p.k_floor[b, i]
        set3(w.force, b, i, f)
        for c in ti.static(range(6)):
            w.knode[b, i, c] = kk[c]


@ti.func
def contact(m: ti.template(), s: ti.template(), w: ti.template(), b,
            has_planes: ti.template()):
    """Frictionless contact: each touching node's contact forces λ ≥ 0 on its (up
    to two) bone normals, the least unbalanced force (NNLS); each bone takes its
    share by the lever rule."""
    for i in range(w.y.shape[1]):
        set3(w.contact_force, b, i, vec3(0.0))
        s.contact_lam[b, i, 0] = 0.0
        s.contact_lam[b, i, 1] = 0.0
        c0 = s.contact_bone[b, i, 0]
        c1 = s.contact_bone[b, i, 1]
        if c0 >= 0 and m.fixed[i] == 0:
            n0 = vec3(s.contact_n[b, i, 0], s.contact_n[b, i, 1], s.contact_n[b, i, 2])
            n1 = vec3(s.contact_n[b, i, 3], s.contact_n[b, i, 4], s.contact_n[b, i, 5])
            f = get3(w.force, b, i)
            m0 = n0
            m1 = n1
            fp = f
            if ti.static(has_planes):  # the plane takes its normal part
                pn = get3s(m.plane_n, i)
                m0 = tangential(m0, pn)
                m1 = tangential(m1, pn)
                fp = tangential(fp, pn)
            lam0, lam1 = contact_forces(fp, m0, m1, c1 >= 0)
            s.contact_lam[b, i, 0] = lam0
            s.contact_lam[b, i, 1] = lam1
            set3(w.contact_force, b, i, lam0 * n0 + lam1 * n1)
            for j in ti.static(range(2)):  # the bones take it by the lever rule
                cs = s.contact_bone[b, i, j]
                lam = s.contact_lam[b, i, j]
                if cs >= 0 and lam > 0.0:
                    cf = lam * vec3(s.contact_n[b, i, 3 * j], s.contact_n[b, i, 3 * j + 1],
                                    s.contact_n[b, i, 3 * j + 2])
                    lw = lever_weights(s.contact_t[b, i, j])
                    ia = m.bones[cs, 0]
                    ib = m.bones[cs, 1]
                    set3(w.force, b, ia, get3(w.force, b, ia) - lw[0] * cf)
                    set3(w.force, b, ib, get3(w.force, b, ib) - lw[1] * cf)


@ti.func
def _held_stiffness(m: ti.template(), s: ti.template(), b, i, K, trace,
                    has_bones: ti.template(), has_planes: ti.template()):
    """Node i's stiffness held to what it presses on (a bone's tangent plane, the
    crease of two, its plane): (K, the crease direction or 0, the two bones it
    presses on or -1)."""
    press0 = -1  # bones the node presses on: it stays on them
    press1 = -1
    crease = vec3(0.0)
    if ti.static(has_bones):
        if s.contact_lam[b, i, 0] > 0.0:
            press0 = s.contact_bone[b, i, 0]
        if s.contact_lam[b, i, 1] > 0.0:
            press1 = s.contact_bone[b, i, 1]
        n0 = vec3(s.contact_n[b, i, 0], s.contact_n[b, i, 1], s.contact_n[b, i, 2])
        n1 = vec3(s.contact_n[b, i, 3], s.contact_n[b, i, 4], s.contact_n[b, i, 5])
        if press0 >= 0 and press1 >= 0:
            # in a crease: the step runs along it (⟂ both normals)
            e = n0.cross(n1)
            if e.norm() > 1e-6:
                crease = e.normalized()
            else:
                press1 = -1
        if press0 >= 0 and press1 < 0:
            K = restrict_to_plane(K, n0, trace)
        elif press1 >= 0 and press0 < 0:
            K = restrict_to_plane(K, n1, trace)
    if ti.static(has_planes):
        pn = get3s(m.plane_n, i)
        if pn.dot(pn) > 0.0:
            K = restrict_to_plane(K, pn, trace)
    return K, crease, press0, press1


@ti.func
def step(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b, alpha,
         contact_eps, drift, has_bones: ti.template(), has_planes: ti.template()):
    """Each free node's block-Jacobi step from y, held to its plane and bones;
    returns (the largest unbalanced force, its power on the step) for the
    stop rule and the restart."""
    res = 0.0
    power = 0.0
    for i in range(w.y.shape[1]):
        if m.fixed[i] == 0:
            r = get3(w.force, b, i)
            if ti.static(has_bones):
                r += get3(w.contact_force, b, i)
            if ti.static(has_planes):
                pn = get3s(m.plane_n, i)
                if pn.dot(pn) > 0.0:
                    r = tangential(r, pn)
            K0 = unpack_sym3(get6(w.knode, b, i))
            K, crease, press0, press1 = _held_stiffness(m, s, b, i, K0,
                                                        K0[0, 0] + K0[1, 1] + K0[2, 2],
                                                        has_bones, has_planes)
            res = ti.max(res, r.dot(r))  # squared until the end
            d = vec3(0.0)
            if crease.dot(crease) > 0.0:
                d = (crease.dot(r) / (crease.dot(K @ crease))) * crease
                if ti.static(has_planes):   # plane and two bones: held
                    pn = get3s(m.plane_n, i)
                    if pn.dot(pn) > 0.0:
                        d = vec3(0.0)
            else:
                d = solve_sym3(K, r)
            q = get3(w.y, b, i) + alpha * capped(d, p.step_cap[b, i])
            if ti.static(has_planes):
                pn = get3s(m.plane_n, i)
                if pn.dot(pn) > 0.0:
                    q = project_to_plane(q, get3s(m.plane_p, i), pn)
            if ti.static(has_bones):
                if m.can_contact[i] != 0:
                    # slide on the bones it presses on; a bone the trial step
                    # enters joins its contact set (`place`)
                    q = place(w.y, w, b, i, q, press0, press1, m.bones, p.bone_r,
                               m.bones.shape[0], s.contact_bone, s.contact_t, s.contact_n,
                               contact_eps, drift)
            vi = q - get3(s.x, b, i)
            power += r.dot(vi)
            set3(s.v, b, i, vi)
            set3(s.x, b, i, q)
    return ti.sqrt(res), power


@ti.func
def stop_at_y(m: ti.template(), s: ti.template(), w: ti.template(), b, res, tol_b):
    """Stop at y, where the residual was measured (undo the step): a network at
    rest keeps no momentum, one cut short keeps it for a warm start."""
    for i in range(s.x.shape[1]):
        if m.fixed[i] == 0:
            q = get3(w.y, b, i)
            if res <= tol_b:
                set3(s.v, b, i, vec3(0.0))
            else:
                set3(s.v, b, i, get3(s.v, b, i) - (get3(s.x, b, i) - q))
            set3(s.x, b, i, q)


@ti.func
def stop(m: ti.template(), s: ti.template(), w: ti.template(), b, it, max_iter, final, res,
         power, k_count, n_iter, tol_b, drift, has_bones: ti.template(),
         staged: ti.template()):
    """The stop rule after sweep ``it`` of a launch of ``max_iter`` + 1 sweeps:
    returns (stopped, the momentum counter, the sweep count) and keeps them,
    with the bones' drift, in the arrays where the network stops — and after
    every sweep if ``staged`` (the next stage's kernel goes on from them)."""
    stopped = 0
    if converged(res, tol_b) or (it == max_iter and final != 0):
        s.residual[b] = res
        if converged(res, tol_b):
            s.done[b] = 1
            k_count = 0
        stop_at_y(m, s, w, b, res, tol_b)
        stopped = 1
    else:
        k_count = momentum_count(k_count, power)
        n_iter += 1
        if it == max_iter:
            # the end of a chunk (a callback follows): the step and the momentum
            # kept, so the next launch continues the same trajectory
            s.residual[b] = res
            stopped = 1
    if ti.static(staged) or stopped != 0:
        s.kcount[b] = k_count
        s.iters[b] = n_iter
        if ti.static(has_bones):
            w.axis[b, m.bones.shape[0], 0] = drift
    return stopped, k_count, n_iter


@ti.func
def open_sweep(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
               k_count, drift, init_contacts, beta_max, momentum, contact_eps,
               has_bones: ti.template()):
    """A sweep's evaluation point y (Nesterov's extrapolation, nodes on bones
    slid along them) and the bones' axes there; on a launch's first sweep with
    ``init_contacts`` the warm start's contact set first.  Returns the drift."""
    if ti.static(has_bones):
        if init_contacts != 0:
            drift += bone_axes(m, s.x, w, b)
            start_contacts(m, p, s, w, b, contact_eps, drift)
    beta = 0.0
    if momentum != 0:
        beta = nesterov_beta(k_count, beta_max)
    extrapolate(m, p, s, w, b, beta)
    if ti.static(has_bones):   # the bones' axes stay at y through the step
        drift += bone_axes(m, w.y, w, b)
        slide_onto_bones(m, p, s, w, b, contact_eps, drift)
    return drift


@ti.func
def close_sweep(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
                alpha, contact_eps, drift, exact_strings: ti.template(),
                has_bones: ti.template(), has_planes: ti.template(),
                nonlinear_law: ti.template()):
    """A sweep's forces at y (the exact strings' already there), contact and
    step; returns (the residual, its power on the step)."""
    element_forces(m, p, w, b, exact_strings, nonlinear_law)
    gather(m, p, w, b, exact_strings)
    if ti.static(has_bones and exact_strings):
        bone_pressure(m, w, b)
        crease_pressure(m, p, s, w, b)
    if ti.static(has_bones):
        contact(m, s, w, b, has_planes)
    res, power = step(m, p, s, w, b, alpha, contact_eps, drift, has_bones, has_planes)
    if ti.static(exact_strings):
        res = path_residual(m, w, b, res)
    return res, power


@ti.kernel
def relax(m: ModelArrays, p: ParamArrays, s: StateArrays, w: Scratch, max_iter: ti.i32,
          final: ti.i32, alpha: float, beta_max: float, momentum: ti.i32, init_contacts: ti.i32,
          contact_eps: float, has_bones: ti.template(), has_planes: ti.template(),
          nonlinear_law: ti.template(), grain: ti.template()):
    """Relax networks ``b`` with ``s.done[b] == 0`` for up to ``max_iter`` sweeps
    (the chain string model: every string element straight; exact strings are
    the staged kernels below).

    ``final`` = 0 marks a chunk that a callback interrupts: its last sweep (index
    ``max_iter``) is applied like the others, so chunked and unchunked runs take
    the same sweeps; the final launch stops at the evaluated point instead.

    ``grain`` (compile-time): iterations of the parallel loop per network.
    Taichi 1.7's CPU backend hands a range-for out to its threads in blocks of
    at least 512 iterations (whatever ``loop_config`` says), so with one
    iteration per network a batch of fewer than ~1000 networks ran on one
    core; with ``grain = CPU_GRAIN`` every network is its own block (the idle
    iterations cost a compare).  On GPUs ``grain = 1``.

    ``has_bones`` / ``has_planes`` / ``nonlinear_law`` (compile-time) drop the
    contact, plane and toe-law code for networks without them (e.g. GA
    lattices).
    """
    for slot in range(s.x.shape[0] * grain):
        b = slot // grain
        if slot % grain == 0 and s.done[b] == 0:
            # how far the bones' ends have moved (mm; `place`'s skin), kept
            # across a callback's launches in the row after the bones' axes
            drift = 0.0
            if ti.static(has_bones):
                drift = w.axis[b, m.bones.shape[0], 0]
            # per-network counters live in registers until the network stops:
            # neighbouring networks share cache lines, and run on other threads
            k_count = s.kcount[b]
            n_iter = s.iters[b]
            tol_b = p.tol[b]
            for it in range(max_iter + 1):
                drift = open_sweep(m, p, s, w, b, k_count, drift,
                                   ti.select(it == 0, init_contacts, 0), beta_max, momentum,
                                   contact_eps, has_bones)
                res, power = close_sweep(m, p, s, w, b, alpha, contact_eps, drift, False,
                                         has_bones, has_planes, nonlinear_law)
                stopped, k_count, n_iter = stop(m, s, w, b, it, max_iter, final, res, power,
                                                k_count, n_iter, tol_b, drift, has_bones,
                                                False)
                if stopped != 0:
                    break


# Exact strings (issue 19): the same sweep in three kernels, launched per sweep
# by the solver.  A string's path is the costliest stage to compile, and
# Taichi's whole-kernel CSE grows faster than the code: on this 2-core machine
# a small exact model compiled and solved cold in 42.6 s fused, 23.1 s staged
# (the stages' parts apart: paths 15 s, the rest 9 s; the three stages as
# three loops of one kernel: 104 s).  The price is a launch per stage (≥ 60 µs
# each, bound once: `ti_tendon.solvers.launch`) and the networks meeting at
# each stage's end: 12 draped fingers 1.69 s against 1.09 s fused.  Without
# fast math the two give the same bits (same sweeps, same positions); with it,
# rounding differs across the kernels' boundaries (docs/engine.md).

@ti.kernel
def sweep_open(m: ModelArrays, p: ParamArrays, s: StateArrays, w: Scratch,
               init_contacts: ti.i32, beta_max: float, momentum: ti.i32, contact_eps: float,
               grain: ti.template()):
    """Exact strings' sweep, stage 1: the evaluation point y of every running
    network (`open_sweep`)."""
    for slot in range(s.x.shape[0] * grain):
        b = slot // grain
        if slot % grain == 0 and s.done[b] == 0:
            w.axis[b, m.bones.shape[0], 0] = open_sweep(
                m, p, s, w, b, s.kcount[b], w.axis[b, m.bones.shape[0], 0], init_contacts,
                beta_max, momentum, contact_eps, True)


@ti.kernel
def sweep_paths(m: ModelArrays, p: ParamArrays, s: StateArrays, w: Scratch,
                straight_floor: float, path_iter: ti.i32, nonlinear_law: ti.template(),
                grain: ti.template()):
    """Exact strings' sweep, stage 2: every string's shortest path at y, its
    tension and end forces (`string_path`).  One thread per network, like the
    other stages: one thread per string was slower on this 2-core machine
    (12 draped fingers: 1.77–2.20 s against 1.60 s)."""
    for slot in range(s.x.shape[0] * grain):
        b = slot // grain
        if slot % grain == 0 and s.done[b] == 0:
            for k in range(m.strs.shape[0]):
                string_path(m, p, s, w, b, k, straight_floor, path_iter, nonlinear_law)


@ti.kernel
def sweep_close(m: ModelArrays, p: ParamArrays, s: StateArrays, w: Scratch, it: ti.i32,
                max_iter: ti.i32, final: ti.i32, alpha: float, contact_eps: float,
                has_planes: ti.template(), nonlinear_law: ti.template(), grain: ti.template()):
    """Exact strings' sweep, stage 3: forces, contact, step and the stop rule
    (`close_sweep`, `stop`) of sweep ``it`` of a launch of ``max_iter`` + 1."""
    for slot in range(s.x.shape[0] * grain):
        b = slot // grain
        if slot % grain == 0 and s.done[b] == 0:
            drift = w.axis[b, m.bones.shape[0], 0]
            res, power = close_sweep(m, p, s, w, b, alpha, contact_eps, drift, True, True,
                                     has_planes, nonlinear_law)
            stop(m, s, w, b, it, max_iter, final, res, power, s.kcount[b], s.iters[b],
                 p.tol[b], drift, True, True)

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

Contact (frictionless, unilateral) is an active set per node of up to two
bones, kept in the `State` (``contact_bone`` (B, N, 2)), so a warm start keeps
it: a bone the trial step enters joins the node's set; the contact forces come
from a 2-variable NNLS (the least unbalanced force with λ ≥ 0 on each normal);
a node pressing on one bone steps in its tangent plane and is put back on its
surface, a node pressing on two steps along their crease (the null space of
both normals) and is put back on both surfaces (`_onto_crease`).  Each
contact force goes to its own bone's end nodes by the lever rule.  (Held
outside each bone separately, a node pressed into the crease where two
capsules meet was pushed back and forth and never converged: issue 10.)

Scratch arrays hold, when the kernel returns, the quantities of the last
evaluated state: tension per element, gathered force per node (elements +
load + contact shares on bone ends) and the contact force per node.
"""
import taichi as ti

CPU_GRAIN = 512  # see `relax`

from .contact import capsule_gap, contact_forces, onto_crease
from .node import capped, converged, nesterov_beta, project_to_plane, restrict_to_plane, tangential
from .paths import shortest_path
from .physics import (STRING, XX, YY, ZZ,
                      element_stiffness, element_tension,
                      element_tension_and_stiffness, lever_weights,
                      solve_sym3, unpack_sym3, vec3)

mat3 = ti.math.mat3


@ti.func
def _get3(a: ti.template(), b, i):
    return ti.Vector([a[b, i, 0], a[b, i, 1], a[b, i, 2]])


@ti.func
def _set3(a: ti.template(), b, i, v):
    a[b, i, 0] = v[0]
    a[b, i, 1] = v[1]
    a[b, i, 2] = v[2]


@ti.func
def _get3s(a: ti.template(), i):
    return ti.Vector([a[i, 0], a[i, 1], a[i, 2]])


@ti.func
def _get6(a: ti.template(), b, i):
    return ti.Vector([a[b, i, 0], a[b, i, 1], a[b, i, 2], a[b, i, 3], a[b, i, 4], a[b, i, 5]])


@ti.func
def _gap(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), c):
    """`capsule_gap` of point p and capsule c of network b."""
    t, n, dist = capsule_gap(p, _get3(x, b, bones[c, 0]), _get3(x, b, bones[c, 1]), bone_r[b, c])
    return t, n, dist


@ti.func
def _onto_crease(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), c0, c1):
    """`onto_crease` of point p and capsules c0, c1 of network b."""
    return onto_crease(p, _get3(x, b, bones[c0, 0]), _get3(x, b, bones[c0, 1]), bone_r[b, c0],
                       _get3(x, b, bones[c1, 0]), _get3(x, b, bones[c1, 1]), bone_r[b, c1])


@ti.func
def _place(x: ti.template(), b, i, p, keep0, keep1, bones: ti.template(),
           bone_r: ti.template(), n_bones, contact_bone: ti.template(),
           contact_t: ti.template(), contact_n: ti.template(), eps):
    """Hold point p (node i) outside every capsule and record its contact set.

    The active set (issue 10): ``keep0``/``keep1`` are bones p stays on (it
    pressed on them, -1: none); a bone p has entered joins them.  On one bone p
    goes to that surface, on two to their crease (`_onto_crease`); a third bone
    entered (three capsules meeting) pushes it out radially.  The contact set
    recorded (up to two bones, with axis parameter t and normal n) is every
    bone p then touches (distance ≤ r (1 + eps))."""
    a0 = keep0
    a1 = keep1
    if a0 < 0:
        a0 = a1
        a1 = -1
    for c in range(n_bones):
        if c != a0 and c != a1:
            t, n, dist = _gap(x, b, p, bones, bone_r, c)
            if dist < bone_r[b, c]:
                if a0 < 0:
                    a0 = c
                elif a1 < 0:
                    a1 = c
    if a1 >= 0:
        p = _onto_crease(x, b, p, bones, bone_r, a0, a1)
    elif a0 >= 0:
        t, n, dist = _gap(x, b, p, bones, bone_r, a0)
        p += (bone_r[b, a0] - dist) * n
    contact_bone[b, i, 0] = -1
    contact_bone[b, i, 1] = -1
    s = 0
    for c in range(n_bones):
        t, n, dist = _gap(x, b, p, bones, bone_r, c)
        if dist < bone_r[b, c] and c != a0 and c != a1:
            p += (bone_r[b, c] - dist) * n   # a third capsule: pushed out radially
            dist = bone_r[b, c]
        if dist <= bone_r[b, c] * (1.0 + eps) and s < 2:
            contact_bone[b, i, s] = c
            contact_t[b, i, s] = t
            for k in ti.static(range(3)):
                contact_n[b, i, 3 * s + k] = n[k]
            s += 1
    return p


@ti.func
def _string_forces(y: ti.template(), b, k, e0, n_seg, strs: ti.template(), own: ti.template(),
                   toe_strain: ti.template(), toe_shape: ti.template(), bridge_x: ti.template(),
                   bridge_n: ti.template(), trial: ti.template(), stick: ti.template(),
                   pc_int: ti.template(), pc_n: ti.template(), pc_num: ti.template(),
                   pc_dir: ti.template(), path_res: ti.template(), tension: ti.template(),
                   fe: ti.template(), fe_end: ti.template(), ke: ti.template(),
                   ke_end: ti.template(), bones: ti.template(), bone_r: ti.template(),
                   straight_floor, path_iter, has_toe: ti.template()):
    """String k (internal elements e0 … e0 + n_seg − 1) as one element: its path,
    length and tension T; T along the path's tangent on its first node (fe of
    e0) and on its last (fe_end of its last element), with the stiffness of
    the straight piece at each end, ``k' t tᵀ + T/ℓ (I − t tᵀ)`` (ℓ floored at
    ``straight_floor`` × the radius of a bone the piece wraps)."""
    na = strs[k, 2]
    nb = strs[k, 3]
    total, gmax, n = shortest_path(y, b, k, na, nb, path_iter, bridge_x, bridge_n, trial, stick,
                                   bones, bone_r, pc_num, pc_int, pc_dir)
    pc_n[b, k] = n
    path_res[b, k] = gmax
    own[b, k, 2] = total
    k_axial = own[b, k, 1]
    t = 0.0
    dt = k_axial
    if ti.static(has_toe):
        t, dt = element_tension_and_stiffness(total, own[b, k, 0], k_axial, True,
                                              toe_strain[e0], toe_shape[e0])
    else:
        t = element_tension(total, own[b, k, 0], k_axial, True)
    e_last = e0 + n_seg - 1
    for e in range(e0, e_last + 1):
        tension[b, e] = t
        _set3(fe, b, e, vec3(0.0))
        _set3(fe_end, b, e, vec3(0.0))
        for c in ti.static(range(6)):
            ke[b, e, c] = 0.0
            ke_end[b, e, c] = 0.0
    for end in ti.static(range(2)):
        j = 0 if end == 0 else n
        d = vec3(pc_dir[b, k, j, 3 * end], pc_dir[b, k, j, 3 * end + 1],
                 pc_dir[b, k, j, 3 * end + 2])
        ell = pc_num[b, k, j, 0]
        c = pc_int[b, k, j, 0]
        if c >= 0:
            ell = ti.max(pc_num[b, k, j, 2 + end], straight_floor * bone_r[b, c])
        kb = element_stiffness(d, ell, t, dt, t <= 0.0, 1.0, True)
        if end == 0:
            _set3(fe, b, e0, t * d)
            for m in ti.static(range(6)):
                ke[b, e0, m] = kb[m]
        else:
            _set3(fe_end, b, e_last, t * d)
            for m in ti.static(range(6)):
                ke_end[b, e_last, m] = kb[m]


@ti.kernel
def relax(x: ti.types.ndarray(), v: ti.types.ndarray(), kcount: ti.types.ndarray(),
          load: ti.types.ndarray(), rest: ti.types.ndarray(), k_axial: ti.types.ndarray(),
          k_floor: ti.types.ndarray(), toe_strain: ti.types.ndarray(),
          toe_shape: ti.types.ndarray(), ends: ti.types.ndarray(), kind: ti.types.ndarray(),
          inc_ptr: ti.types.ndarray(), inc_elem: ti.types.ndarray(),
          inc_sign: ti.types.ndarray(), fixed: ti.types.ndarray(), plane_n: ti.types.ndarray(),
          plane_p: ti.types.ndarray(), can_contact: ti.types.ndarray(),
          bones: ti.types.ndarray(), bone_r: ti.types.ndarray(), step_cap: ti.types.ndarray(),
          tol: ti.types.ndarray(), iters: ti.types.ndarray(), residual: ti.types.ndarray(),
          done: ti.types.ndarray(), y: ti.types.ndarray(), fe: ti.types.ndarray(),
          ke: ti.types.ndarray(), tension: ti.types.ndarray(), force: ti.types.ndarray(),
          knode: ti.types.ndarray(), contact_force: ti.types.ndarray(),
          contact_bone: ti.types.ndarray(), contact_t: ti.types.ndarray(),
          contact_n: ti.types.ndarray(), contact_lam: ti.types.ndarray(),
          own: ti.types.ndarray(), strs: ti.types.ndarray(), bridge_x: ti.types.ndarray(),
          bridge_n: ti.types.ndarray(), trial: ti.types.ndarray(), stick: ti.types.ndarray(),
          pc_int: ti.types.ndarray(), pc_n: ti.types.ndarray(), pc_num: ti.types.ndarray(),
          pc_dir: ti.types.ndarray(), path_res: ti.types.ndarray(), fe_end: ti.types.ndarray(),
          ke_end: ti.types.ndarray(), straight_floor: float, path_iter: ti.i32,
          exact_strings: ti.template(), max_iter: ti.i32, final: ti.i32, alpha: float,
          beta_max: float, momentum: ti.i32, init_contacts: ti.i32, contact_eps: float,
          has_bones: ti.template(), has_planes: ti.template(), has_toe: ti.template(),
          grain: ti.template()):
    """Relax networks ``b`` with ``done[b] == 0`` for up to ``max_iter`` sweeps.

    ``final`` = 0 marks a chunk that a callback interrupts: its last sweep (index
    ``max_iter``) is applied like the others, so chunked and unchunked runs take
    the same sweeps; the final launch stops at the evaluated point instead.

    ``grain`` (compile-time): iterations of the parallel loop per network.
    Taichi 1.7's CPU backend hands a range-for out to its threads in blocks of
    at least 512 iterations (whatever ``loop_config`` says), so with one
    iteration per network a batch of fewer than ~1000 networks ran on one
    core; with ``grain = CPU_GRAIN`` every network is its own block (the idle
    iterations cost a compare).  On GPUs ``grain = 1``.

    ``has_bones`` / ``has_planes`` / ``has_toe`` (compile-time) drop the contact,
    plane and toe-law code for networks without them (e.g. GA lattices).
    """
    n_net = x.shape[0]
    n_nodes = x.shape[1]
    n_elem = ends.shape[0]
    n_bones = bones.shape[0]
    for slot in range(n_net * grain):
        b = slot // grain
        if slot % grain == 0 and done[b] == 0:
            if ti.static(has_bones):
                if init_contacts != 0:
                    for i in range(n_nodes):
                        contact_bone[b, i, 0] = -1
                        contact_bone[b, i, 1] = -1
                        if can_contact[i] != 0:
                            # a warm start's contact set: the bones it touches now
                            p = _place(x, b, i, _get3(x, b, i), -1, -1, bones, bone_r,
                                       n_bones, contact_bone, contact_t, contact_n,
                                       contact_eps)
                            _set3(x, b, i, p)
            # per-network counters live in registers until the network stops:
            # neighbouring networks share cache lines, and run on other threads
            k_count = kcount[b]
            n_iter = iters[b]
            tol_b = tol[b]
            for it in range(max_iter + 1):
                # ---- extrapolate (Nesterov) to the evaluation point y -------
                beta = 0.0
                if momentum != 0:
                    beta = nesterov_beta(k_count, beta_max)
                for i in range(n_nodes):
                    p = _get3(x, b, i)
                    if fixed[i] == 0:
                        # x and v lie in a node's plane: so does y.  Momentum is
                        # capped like the step, so no node runs away (mechanisms)
                        p += capped(beta * _get3(v, b, i), step_cap[b, i])
                    _set3(y, b, i, p)
                if ti.static(has_bones):  # after every y is set: bone ends move too
                    for i in range(n_nodes):
                        if fixed[i] == 0 and can_contact[i] != 0:
                            # touching at x: extrapolate along the surface (or crease)
                            p = _place(y, b, i, _get3(y, b, i), contact_bone[b, i, 0],
                                       contact_bone[b, i, 1], bones, bone_r, n_bones,
                                       contact_bone, contact_t, contact_n, contact_eps)
                            _set3(y, b, i, p)
                # ---- element pass ------------------------------------------
                if ti.static(exact_strings):
                    # every string one element: its shortest path (kernels/paths.py),
                    # one tension from its length, pulling its two end nodes along
                    # the path's tangents there (the length's gradient)
                    for k in range(strs.shape[0]):
                        e0 = strs[k, 0]
                        if kind[e0] == STRING:
                            _string_forces(y, b, k, e0, strs[k, 1], strs, own, toe_strain,
                                           toe_shape, bridge_x, bridge_n, trial, stick, pc_int,
                                           pc_n, pc_num, pc_dir, path_res, tension, fe, fe_end,
                                           ke, ke_end, bones, bone_r, straight_floor, path_iter,
                                           has_toe)
                for e in range(n_elem):
                    if not (exact_strings and kind[e] == STRING):
                        d = _get3(y, b, ends[e, 1]) - _get3(y, b, ends[e, 0])
                        length = d.norm()
                        n = d / ti.max(length, 1e-30)
                        k = k_axial[b, e]
                        t = 0.0
                        dt = k
                        if ti.static(has_toe):
                            t, dt = element_tension_and_stiffness(length, rest[b, e], k,
                                                                  kind[e] == STRING,
                                                                  toe_strain[e], toe_shape[e])
                        else:
                            t = element_tension(length, rest[b, e], k, kind[e] == STRING)
                        tension[b, e] = t
                        _set3(fe, b, e, t * n)
                        # the step's stiffness; a slack string keeps its material
                        # part (slack_scale 1): no over-shoot when it tightens, no
                        # slack↔taut limit cycles
                        kb = element_stiffness(n, ti.max(length, 1e-30), t, dt, t <= 0.0,
                                               1.0, True)
                        for c in ti.static(range(6)):
                            ke[b, e, c] = kb[c]
                        if ti.static(exact_strings):
                            _set3(fe_end, b, e, -t * n)
                            for c in ti.static(range(6)):
                                ke_end[b, e, c] = kb[c]
                # ---- node pass: gather forces and stiffness ----------------
                for i in range(n_nodes):
                    f = _get3(load, b, i)
                    kk = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
                    for s in range(inc_ptr[i], inc_ptr[i + 1]):
                        e = inc_elem[s]
                        if ti.static(exact_strings):
                            if inc_sign[s] > 0.0:
                                f += _get3(fe, b, e)
                                kk += _get6(ke, b, e)
                            else:
                                f += _get3(fe_end, b, e)
                                kk += _get6(ke_end, b, e)
                        else:
                            f += inc_sign[s] * _get3(fe, b, e)
                            kk += _get6(ke, b, e)
                    for c in ti.static((XX, YY, ZZ)):  # a node with nothing taut around it
                        kk[c] += k_floor[b, i]
                    _set3(force, b, i, f)
                    for c in ti.static(range(6)):
                        knode[b, i, c] = kk[c]
                if ti.static(has_bones and exact_strings):
                    # each wrapped piece presses its bone: −T (dir_p + dir_q), by the lever rule
                    for k in range(strs.shape[0]):
                        e0 = strs[k, 0]
                        if kind[e0] == STRING:
                            for j in range(pc_n[b, k] + 1):
                                c = pc_int[b, k, j, 0]
                                if c >= 0:
                                    push = tension[b, e0] * vec3(
                                        pc_dir[b, k, j, 0] + pc_dir[b, k, j, 3],
                                        pc_dir[b, k, j, 1] + pc_dir[b, k, j, 4],
                                        pc_dir[b, k, j, 2] + pc_dir[b, k, j, 5])
                                    w = lever_weights(pc_num[b, k, j, 1])
                                    ia = bones[c, 0]
                                    ib = bones[c, 1]
                                    _set3(force, b, ia, _get3(force, b, ia) - w[0] * push)
                                    _set3(force, b, ib, _get3(force, b, ib) - w[1] * push)
                # ---- node pass: frictionless contact -----------------------
                if ti.static(has_bones):
                    for i in range(n_nodes):
                        _set3(contact_force, b, i, vec3(0.0))
                        contact_lam[b, i, 0] = 0.0
                        contact_lam[b, i, 1] = 0.0
                        c0 = contact_bone[b, i, 0]
                        c1 = contact_bone[b, i, 1]
                        if c0 >= 0 and fixed[i] == 0:
                            n0 = vec3(contact_n[b, i, 0], contact_n[b, i, 1], contact_n[b, i, 2])
                            n1 = vec3(contact_n[b, i, 3], contact_n[b, i, 4], contact_n[b, i, 5])
                            f = _get3(force, b, i)
                            m0 = n0
                            m1 = n1
                            fp = f
                            if ti.static(has_planes):  # the plane takes its normal part
                                pn = _get3s(plane_n, i)
                                m0 = tangential(m0, pn)
                                m1 = tangential(m1, pn)
                                fp = tangential(fp, pn)
                            lam0, lam1 = contact_forces(fp, m0, m1, c1 >= 0)
                            contact_lam[b, i, 0] = lam0
                            contact_lam[b, i, 1] = lam1
                            _set3(contact_force, b, i, lam0 * n0 + lam1 * n1)
                            for s in ti.static(range(2)):  # the bones take it by the lever rule
                                cs = contact_bone[b, i, s]
                                lam = contact_lam[b, i, s]
                                if cs >= 0 and lam > 0.0:
                                    cf = lam * vec3(contact_n[b, i, 3 * s],
                                                    contact_n[b, i, 3 * s + 1],
                                                    contact_n[b, i, 3 * s + 2])
                                    w = lever_weights(contact_t[b, i, s])
                                    ia = bones[cs, 0]
                                    ib = bones[cs, 1]
                                    _set3(force, b, ia, _get3(force, b, ia) - w[0] * cf)
                                    _set3(force, b, ib, _get3(force, b, ib) - w[1] * cf)
                # ---- node pass: residual, block-Jacobi step, constraints ---
                res = 0.0
                power = 0.0
                for i in range(n_nodes):
                    if fixed[i] == 0:
                        r = _get3(force, b, i)
                        K = unpack_sym3(_get6(knode, b, i))
                        trace = K[0, 0] + K[1, 1] + K[2, 2]
                        press0 = -1  # bones the node presses on: it stays on them
                        press1 = -1
                        crease = vec3(0.0)
                        if ti.static(has_bones):
                            r += _get3(contact_force, b, i)
                            if contact_lam[b, i, 0] > 0.0:
                                press0 = contact_bone[b, i, 0]
                            if contact_lam[b, i, 1] > 0.0:
                                press1 = contact_bone[b, i, 1]
                            n0 = vec3(contact_n[b, i, 0], contact_n[b, i, 1], contact_n[b, i, 2])
                            n1 = vec3(contact_n[b, i, 3], contact_n[b, i, 4], contact_n[b, i, 5])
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
                            pn = _get3s(plane_n, i)
                            if pn.dot(pn) > 0.0:
                                r = tangential(r, pn)
                                K = restrict_to_plane(K, pn, trace)
                        res = ti.max(res, r.dot(r))  # squared until the end
                        step = vec3(0.0)
                        if crease.dot(crease) > 0.0:
                            step = (crease.dot(r) / (crease.dot(K @ crease))) * crease
                            if ti.static(has_planes):   # plane and two bones: held
                                pn = _get3s(plane_n, i)
                                if pn.dot(pn) > 0.0:
                                    step = vec3(0.0)
                        else:
                            step = solve_sym3(K, r)
                        p = _get3(y, b, i) + alpha * capped(step, step_cap[b, i])
                        if ti.static(has_planes):
                            pn = _get3s(plane_n, i)
                            if pn.dot(pn) > 0.0:
                                p = project_to_plane(p, _get3s(plane_p, i), pn)
                        if ti.static(has_bones):
                            if can_contact[i] != 0:
                                # slide on the bones it presses on; a bone the trial
                                # step enters joins its contact set (`_place`)
                                p = _place(y, b, i, p, press0, press1, bones, bone_r, n_bones,
                                           contact_bone, contact_t, contact_n, contact_eps)
                        vi = p - _get3(x, b, i)
                        power += r.dot(vi)
                        _set3(v, b, i, vi)
                        _set3(x, b, i, p)
                res = ti.sqrt(res)
                if ti.static(exact_strings):
                    # a bridge point off its shortest path is a massless point
                    # with the unbalanced force T |∇L|: the network is not at rest
                    for k in range(strs.shape[0]):
                        if kind[strs[k, 0]] == STRING:
                            res = ti.max(res, tension[b, strs[k, 0]] * path_res[b, k])
                if it == max_iter and final == 0 and not converged(res, tol_b):
                    # the end of a chunk (a callback follows): keep the step and the
                    # momentum, so the next launch continues the same trajectory
                    residual[b] = res
                    if power < 0.0:
                        k_count = 0
                    else:
                        k_count += 1
                    kcount[b] = k_count
                    iters[b] = n_iter + 1
                    break
                if converged(res, tol_b) or it == max_iter:
                    # stop at y, where the residual was measured (undo the step)
                    residual[b] = res
                    if converged(res, tol_b):
                        done[b] = 1
                        k_count = 0
                    kcount[b] = k_count
                    iters[b] = n_iter
                    for i in range(n_nodes):
                        if fixed[i] == 0:
                            p = _get3(y, b, i)
                            if res <= tol_b:  # at rest: a warm start has no momentum
                                _set3(v, b, i, vec3(0.0))
                            else:
                                _set3(v, b, i, _get3(v, b, i) - (_get3(x, b, i) - p))
                            _set3(x, b, i, p)
                    break
                if power < 0.0:
                    k_count = 0  # gradient restart: the force opposes the motion
                else:
                    k_count += 1
                n_iter += 1


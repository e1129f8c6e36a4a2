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
them, and the restart itself.  Known limit: a node is held outside each bone
separately, so a string pressed into the concave crease where two capsules
meet can stall (reported as not converged, never answered).

Scratch arrays hold, when the kernel returns, the quantities of the last
evaluated state: tension per element, gathered force per node (elements +
load + contact shares on bone ends) and the contact force per node.
"""
import taichi as ti

CPU_GRAIN = 512  # see `relax`

from .physics import (STRING, XX, YY, ZZ, capsule_parameter,
                      capsule_surface_point, element_stiffness, element_tension,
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
def _tangent(K, n, scale):
    """K restricted to the plane ⟂ n, made invertible along n."""
    P = mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) - n.outer_product(n)
    return P @ K @ P + scale * n.outer_product(n)


@ti.func
def _onto_surface(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), c):
    """Closest point to p on the surface of capsule c (p off its axis)."""
    return capsule_surface_point(p, _get3(x, b, bones[c, 0]), _get3(x, b, bones[c, 1]),
                                 bone_r[c])


@ti.func
def _project_out_of_bones(x: ti.template(), b, i, p, bones: ti.template(),
                          bone_r: ti.template(), n_bones, contact_bone: ti.template(),
                          contact_t: ti.template(), contact_n: ti.template(), eps):
    """Push point p out of every capsule; record the (last) touching bone."""
    contact_bone[b, i] = -1
    for _ in range(2):  # twice: leaving one capsule may enter its neighbour
        for c in range(n_bones):
            xa = _get3(x, b, bones[c, 0])
            xb = _get3(x, b, bones[c, 1])
            ab = xb - xa
            t = capsule_parameter(p, xa, xb)
            q = xa + t * ab
            d = p - q
            dist = d.norm()
            r = bone_r[c]
            if dist <= r * (1.0 + eps):
                n = vec3(0.0)
                if dist > 1e-12 * r:
                    n = d / dist
                else:  # on the axis: leave along any perpendicular
                    perp = ab.cross(vec3(1.0, 0.0, 0.0))
                    if perp.norm() < 1e-6 * ab.norm():
                        perp = ab.cross(vec3(0.0, 1.0, 0.0))
                    n = perp.normalized()
                if dist < r:
                    p = q + n * r
                contact_bone[b, i] = c
                contact_t[b, i] = t
                _set3(contact_n, b, i, n)
    return p


@ti.kernel
def relax(x: ti.types.ndarray(), v: ti.types.ndarray(), kcount: ti.types.ndarray(),
          load: ti.types.ndarray(), rest: ti.types.ndarray(), k_axial: ti.types.ndarray(),
          k_floor: ti.types.ndarray(), toe_strain: ti.types.ndarray(),
          toe_shape: ti.types.ndarray(),
          ends: ti.types.ndarray(), kind: ti.types.ndarray(),
          inc_ptr: ti.types.ndarray(), inc_elem: ti.types.ndarray(),
          inc_sign: ti.types.ndarray(),
          fixed: ti.types.ndarray(), plane_n: ti.types.ndarray(), plane_p: ti.types.ndarray(),
          can_contact: ti.types.ndarray(), bones: ti.types.ndarray(),
          bone_r: ti.types.ndarray(), step_cap: ti.types.ndarray(),
          tol: ti.types.ndarray(), iters: ti.types.ndarray(), residual: ti.types.ndarray(),
          done: ti.types.ndarray(), y: ti.types.ndarray(), fe: ti.types.ndarray(),
          ke: ti.types.ndarray(), tension: ti.types.ndarray(), force: ti.types.ndarray(),
          knode: ti.types.ndarray(), contact_force: ti.types.ndarray(),
          contact_bone: ti.types.ndarray(), contact_t: ti.types.ndarray(),
          contact_n: ti.types.ndarray(),
          max_iter: ti.i32, alpha: float, beta_max: float, momentum: ti.i32,
          init_contacts: ti.i32, contact_eps: float,
          has_bones: ti.template(), has_planes: ti.template(), has_toe: ti.template(),
          grain: ti.template()):
    """Relax networks ``b`` with ``done[b] == 0`` for up to ``max_iter`` sweeps.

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
                        contact_bone[b, i] = -1
                        if can_contact[i] != 0:
                            p = _project_out_of_bones(x, b, i, _get3(x, b, i), bones, bone_r,
                                                      n_bones, contact_bone, contact_t,
                                                      contact_n, contact_eps)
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
                    kc = ti.cast(k_count, float)
                    beta = ti.min(kc / (kc + 3.0), beta_max)
                for i in range(n_nodes):
                    p = _get3(x, b, i)
                    if fixed[i] == 0:
                        # x and v lie in a node's plane: so does y.  Momentum is
                        # capped like the step, so no node runs away (mechanisms)
                        mv = beta * _get3(v, b, i)
                        mn2 = mv.dot(mv)  # squared norms: a sqrt only when capping
                        if mn2 > step_cap[i] * step_cap[i]:
                            mv *= step_cap[i] / ti.sqrt(mn2)
                        p += mv
                    _set3(y, b, i, p)
                if ti.static(has_bones):  # after every y is set: bone ends move too
                    for i in range(n_nodes):
                        if fixed[i] == 0 and can_contact[i] != 0:
                            p = _get3(y, b, i)
                            c = contact_bone[b, i]
                            if c >= 0:  # touching at x: extrapolate along the surface
                                p = _onto_surface(y, b, p, bones, bone_r, c)
                            p = _project_out_of_bones(y, b, i, p, bones, bone_r, n_bones,
                                                      contact_bone, contact_t, contact_n,
                                                      contact_eps)
                            _set3(y, b, i, p)
                # ---- element pass ------------------------------------------
                for e in range(n_elem):
                    d = _get3(y, b, ends[e, 1]) - _get3(y, b, ends[e, 0])
                    length = d.norm()
                    inv = 1.0 / ti.max(length, 1e-30)
                    n = d * inv
                    k = k_axial[b, e]
                    t = 0.0
                    dt = k
                    if ti.static(has_toe):
                        t, dt = element_tension_and_stiffness(length, rest[b, e], k,
                                                              kind[e] == STRING, toe_strain[e],
                                                              toe_shape[e])
                    else:
                        t = element_tension(length, rest[b, e], k, kind[e] == STRING)
                    tension[b, e] = t
                    _set3(fe, b, e, t * n)
                    # a slack string keeps its material stiffness in the step (slack_scale
                    # 1): no over-shoot when it tightens, no slack↔taut limit cycles
                    kb = element_stiffness(n, ti.max(length, 1e-30), t, dt, t <= 0.0, 1.0, True)
                    for c in ti.static(range(6)):
                        ke[b, e, c] = kb[c]
                # ---- node pass: gather forces and stiffness ----------------
                for i in range(n_nodes):
                    f = _get3(load, b, i)
                    kk = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
                    for s in range(inc_ptr[i], inc_ptr[i + 1]):
                        e = inc_elem[s]
                        f += inc_sign[s] * _get3(fe, b, e)
                        kk += _get6(ke, b, e)
                    for c in ti.static((XX, YY, ZZ)):  # a node with nothing taut around it
                        kk[c] += k_floor[b, i]
                    _set3(force, b, i, f)
                    for c in ti.static(range(6)):
                        knode[b, i, c] = kk[c]
                # ---- node pass: frictionless contact -----------------------
                if ti.static(has_bones):
                    for i in range(n_nodes):
                        _set3(contact_force, b, i, vec3(0.0))
                        c = contact_bone[b, i]
                        if c >= 0:
                            n = _get3(contact_n, b, i)
                            lam = -_get3(force, b, i).dot(n)
                            if lam > 0.0:  # pressing in: the bone pushes back
                                cf = lam * n
                                _set3(contact_force, b, i, cf)
                                w = lever_weights(contact_t[b, i])
                                ia = bones[c, 0]
                                ib = bones[c, 1]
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
                        pressing = False
                        if ti.static(has_bones):
                            r += _get3(contact_force, b, i)
                            if contact_bone[b, i] >= 0 and _get3(contact_force, b, i).norm() > 0.0:
                                pressing = True
                                K = _tangent(K, _get3(contact_n, b, i), trace)
                        if ti.static(has_planes):
                            pn = _get3s(plane_n, i)
                            if pn.dot(pn) > 0.0:
                                r -= r.dot(pn) * pn
                                K = _tangent(K, pn, trace)
                        res = ti.max(res, r.dot(r))  # squared until the end
                        step = solve_sym3(K, r)
                        sn2 = step.dot(step)
                        if sn2 > step_cap[i] * step_cap[i]:
                            step *= step_cap[i] / ti.sqrt(sn2)
                        p = _get3(y, b, i) + alpha * step
                        if ti.static(has_planes):
                            pn = _get3s(plane_n, i)
                            if pn.dot(pn) > 0.0:
                                p -= (p - _get3s(plane_p, i)).dot(pn) * pn
                        if ti.static(has_bones):
                            if can_contact[i] != 0:
                                if pressing:  # slide on the bone's surface
                                    p = _onto_surface(y, b, p, bones, bone_r, contact_bone[b, i])
                                p = _project_out_of_bones(y, b, i, p, bones, bone_r, n_bones,
                                                          contact_bone, contact_t, contact_n,
                                                          contact_eps)
                        vi = p - _get3(x, b, i)
                        power += r.dot(vi)
                        _set3(v, b, i, vi)
                        _set3(x, b, i, p)
                res = ti.sqrt(res)
                if res <= tol_b or it == max_iter:
                    # stop at y, where the residual was measured (undo the step)
                    residual[b] = res
                    if res <= tol_b:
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

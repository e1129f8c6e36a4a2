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

The sweep in stages (issue 19), each a ``ti.func`` named for what it computes
and composed in `relax` like MuJoCo's engine stages: `extrapolate`,
`string_paths` (exact strings), `element_forces`, `gather`, `bone_pressure`
(exact strings), `contact`, `step`, `path_residual` (exact strings) and
`stop`.  The arrays travel in four argument packs, declared once here:
`ModelArrays` (the `Model`'s fixed arrays), `ParamArrays` (per-network
parameters), `StateArrays` (what a warm start keeps) and `Scratch` (the
sweep's working arrays; the solver reads its last values).  Each pack member
keeps the name of the array it carries (``ti_tendon.solvers.relaxation``
builds them).
"""
import taichi as ti

CPU_GRAIN = 512  # see `relax`

from .contact import capsule_gap, contact_forces, onto_crease
from .node import (capped, converged, momentum_count, nesterov_beta, project_to_plane,
                   restrict_to_plane, tangential)
from .paths import shortest_path
from .physics import (STRING, XX, YY, ZZ,
                      element_stiffness, element_tension,
                      element_tension_and_stiffness, lever_weights,
                      solve_sym3, unpack_sym3, vec3)

mat3 = ti.math.mat3

_array = ti.types.ndarray()
# the Model's fixed arrays: element ends, kinds and toe law; the node-element
# incidence (CSR); supports; bones (node pairs); each named string's first
# internal element, its count and end nodes (`strs`)
ModelArrays = ti.types.argpack(
    ends=_array, kind=_array, toe_strain=_array, toe_shape=_array, inc_ptr=_array,
    inc_elem=_array, inc_sign=_array, fixed=_array, plane_n=_array, plane_p=_array,
    can_contact=_array, bones=_array, strs=_array)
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
def bone_axes(m: ti.template(), x: ti.template(), w: ti.template(), b):
    """Each bone's axis at x for `_axis_distance_sq`: its first end a, a→b and
    1/|a→b|²; returns how far any bone end moved since the axes were last
    taken (mm; the bones' drift grows by it, for `_place`'s skin)."""
    move = 0.0
    for c in range(m.bones.shape[0]):
        a = _get3(x, b, m.bones[c, 0])
        ab = _get3(x, b, m.bones[c, 1]) - a
        a_was = vec3(w.axis[b, c, 0], w.axis[b, c, 1], w.axis[b, c, 2])
        b_was = a_was + vec3(w.axis[b, c, 3], w.axis[b, c, 4], w.axis[b, c, 5])
        move = ti.max(move, (a - a_was).norm(), (a + ab - b_was).norm())
        for k in ti.static(range(3)):
            w.axis[b, c, k] = a[k]
            w.axis[b, c, 3 + k] = ab[k]
        w.axis[b, c, 6] = 1.0 / ab.dot(ab)
    return move + 1e-9   # (+: the rounding of a + ab)


@ti.func
def _axis_distance_sq(axis: ti.template(), b, p, c):
    """p's squared distance from capsule c's axis (network b), from its axis
    (`bone_axes`).  Compared with a reach widened by 1e-6, a "farther" here is
    farther for `capsule_gap`'s distance too, so skipping the bone changes
    nothing.  (The full gap — both ends loaded, a division, the normal — cost
    ~3/4 of a finger's chain sweep when evaluated for every node and bone,
    though a node touches at most two.)"""
    a = vec3(axis[b, c, 0], axis[b, c, 1], axis[b, c, 2])
    ab = vec3(axis[b, c, 3], axis[b, c, 4], axis[b, c, 5])
    t = ti.math.clamp((p - a).dot(ab) * axis[b, c, 6], 0.0, 1.0)
    d = p - a - t * ab
    return d.dot(d)


@ti.func
def _onto_crease(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), c0, c1):
    """`onto_crease` of point p and capsules c0, c1 of network b."""
    return onto_crease(p, _get3(x, b, bones[c0, 0]), _get3(x, b, bones[c0, 1]), bone_r[b, c0],
                       _get3(x, b, bones[c1, 0]), _get3(x, b, bones[c1, 1]), bone_r[b, c1])


@ti.func
def _skin_holds(w: ti.template(), b, i, p, drift):
    """Whether node i's skin (`_place`) still keeps every bone outside its contact
    set beyond reach of the point p, the bones having drifted to ``drift``."""
    return (w.skin[b, i, 3] - (p - _get3(w.skin, b, i)).norm()
            - (drift - w.skin[b, i, 4])) > 0.0


@ti.func
def _place(x: ti.template(), w: ti.template(), b, i, p, keep0, keep1, bones: ti.template(),
           bone_r: ti.template(), n_bones, contact_bone: ti.template(),
           contact_t: ti.template(), contact_n: ti.template(), eps, drift):
    """Hold point p (node i) outside every capsule and record its contact set.

    The active set (issue 10): ``keep0``/``keep1`` are bones p stays on (it
    pressed on them, -1: none); a bone p has entered joins them.  On one bone p
    goes to that surface, on two to their crease (`_onto_crease`); a third bone
    entered (three capsules meeting) pushes it out radially.  The contact set
    recorded (up to two bones, with axis parameter t and normal n) is every
    bone p then touches (distance ≤ r (1 + eps)).

    The skin (a Verlet list's idea, exact): a full pass over the bones leaves
    the node's clearance — how far beyond its reach r (1 + eps) every bone
    outside its contact set then was — with the point and the bones' drift
    at that time.  A bone's axis distance changes by at most the node's move
    plus the farthest its ends moved (it is 1-Lipschitz in both), so while
    the clearance exceeds those moves no other bone can be entered or
    touched, and only the contact set's and kept bones are tested: the same
    answers (to rounding: the compiled paths differ) without testing every
    bone twice per sweep.  A point put on one bone keeps that bone's t and n
    (it moved along the normal of a convex surface), so it is recorded
    without a second gap.  Measured on 24 finger networks (2-core CPU): a
    chain sweep 46 µs before the axis test, 35 with it, 30 with the skin,
    27.5 with the kept t and n, 21.6 with the fast path for a point lying on
    one bone with no other within its skin (most of a finger's particles)."""
    q = p
    c = keep0
    r = bone_r[b, ti.max(c, 0)]
    fast = False
    if c >= 0 and keep1 < 0 and ti.cast(w.skin[b, i, 5], ti.i32) == c and w.skin[b, i, 6] < 0.0:
        # the common case, a particle lying on one bone with no other near: put
        # it back on that bone (from its axis, `bone_axes`) and record it alone
        a = vec3(w.axis[b, c, 0], w.axis[b, c, 1], w.axis[b, c, 2])
        ab = vec3(w.axis[b, c, 3], w.axis[b, c, 4], w.axis[b, c, 5])
        t = ti.math.clamp((p - a).dot(ab) * w.axis[b, c, 6], 0.0, 1.0)
        d = p - a - t * ab
        dist = d.norm()
        # within the skin even after the move onto the surface (|r − dist|)
        room = (w.skin[b, i, 3] - (p - _get3(w.skin, b, i)).norm() - ti.abs(r - dist)
                - (drift - w.skin[b, i, 4]))
        if dist > 1e-12 * r and room > 0.0:
            n = d / dist
            q = p + (r - dist) * n
            contact_bone[b, i, 0] = c
            contact_bone[b, i, 1] = -1
            contact_t[b, i, 0] = t
            for k in ti.static(range(3)):
                contact_n[b, i, k] = n[k]
            fast = True
    if not fast:
        q = _place_scan(x, w, b, i, p, keep0, keep1, bones, bone_r, n_bones, contact_bone,
                        contact_t, contact_n, eps, drift)
    return q


@ti.func
def _place_scan(x: ti.template(), w: ti.template(), b, i, p, keep0, keep1, bones: ti.template(),
                bone_r: ti.template(), n_bones, contact_bone: ti.template(),
                contact_t: ti.template(), contact_n: ti.template(), eps, drift):
    """`_place` in full: the bones tested (all, or within the skin only its set's
    and the kept ones), the point put on its set, the set recorded, the skin
    renewed after a pass over all bones."""
    a0 = keep0
    a1 = keep1
    if a0 < 0:
        a0 = a1
        a1 = -1
    e0 = ti.cast(w.skin[b, i, 5], ti.i32)
    e1 = ti.cast(w.skin[b, i, 6], ti.i32)
    far_ok = _skin_holds(w, b, i, p, drift)
    for c in range(n_bones):
        if c != a0 and c != a1 and (not far_ok or c == e0 or c == e1):
            r = bone_r[b, c]
            if _axis_distance_sq(w.axis, b, p, c) < (r * (1.0 + 1e-6)) ** 2:
                t, n, dist = _gap(x, b, p, bones, bone_r, c)
                if dist < r:
                    if a0 < 0:
                        a0 = c
                    elif a1 < 0:
                        a1 = c
    t_on = 0.0    # on one bone: p moves along its normal, keeping t and n (convex)
    n_on = vec3(0.0)
    if a1 >= 0:
        p = _onto_crease(x, b, p, bones, bone_r, a0, a1)
    elif a0 >= 0:
        t, n, dist = _gap(x, b, p, bones, bone_r, a0)
        p += (bone_r[b, a0] - dist) * n
        t_on = t
        n_on = n
    far_ok = _skin_holds(w, b, i, p, drift)   # (again: p has moved onto its set)
    contact_bone[b, i, 0] = -1
    contact_bone[b, i, 1] = -1
    s = 0
    clear = 1e300        # (a full pass) the nearest bone outside the set, beyond its reach
    pushed = False
    for c in range(n_bones):
        if not far_ok or c == e0 or c == e1 or c == a0 or c == a1:
            reach = bone_r[b, c] * (1.0 + eps)
            d2 = 0.0
            recorded = False
            on_bone = c == a0 and a1 < 0    # the bone p was just put on: it touches
            if on_bone:
                if s < 2:
                    contact_bone[b, i, s] = c
                    contact_t[b, i, s] = t_on
                    for k in ti.static(range(3)):
                        contact_n[b, i, 3 * s + k] = n_on[k]
                    s += 1
                    recorded = True
                else:
                    clear = -1.0   # (touching a bone it cannot record: no skin)
            else:
                d2 = _axis_distance_sq(w.axis, b, p, c)
            if not on_bone and d2 < (reach * (1.0 + 1e-6)) ** 2:
                t, n, dist = _gap(x, b, p, bones, bone_r, c)
                if dist < bone_r[b, c] and c != a0 and c != a1:
                    p += (bone_r[b, c] - dist) * n   # a third capsule: pushed out radially
                    dist = bone_r[b, c]
                    pushed = True
                if dist <= reach and s < 2:
                    contact_bone[b, i, s] = c
                    contact_t[b, i, s] = t
                    for k in ti.static(range(3)):
                        contact_n[b, i, 3 * s + k] = n[k]
                    s += 1
                    recorded = True
            if not recorded and not on_bone:
                clear = ti.min(clear, ti.sqrt(d2) - reach)
    if not far_ok:   # a full pass: a new skin (none after a push: p moved under it)
        w.skin[b, i, 3] = -1.0
        if not pushed:
            w.skin[b, i, 3] = clear - 1e-9 * (1.0 + p.norm())
        _set3(w.skin, b, i, p)
        w.skin[b, i, 4] = drift
        w.skin[b, i, 5] = contact_bone[b, i, 0]   # (bone indices, exact as floats)
        w.skin[b, i, 6] = contact_bone[b, i, 1]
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



@ti.func
def start_contacts(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
                   contact_eps, drift):
    """A warm start's contact set: the bones each node touches now."""
    for i in range(s.x.shape[1]):
        s.contact_bone[b, i, 0] = -1
        s.contact_bone[b, i, 1] = -1
        if m.can_contact[i] != 0:
            q = _place(s.x, w, b, i, _get3(s.x, b, i), -1, -1, m.bones, p.bone_r, m.bones.shape[0],
                       s.contact_bone, s.contact_t, s.contact_n, contact_eps, drift)
            _set3(s.x, b, i, q)


@ti.func
def extrapolate(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
                beta):
    """The evaluation point y = x + β v (Nesterov), momentum capped like the step."""
    for i in range(s.x.shape[1]):
        q = _get3(s.x, b, i)
        if m.fixed[i] == 0:
            # x and v lie in a node's plane: so does y.  Momentum is capped like
            # the step, so no node runs away (mechanisms)
            q += capped(beta * _get3(s.v, b, i), p.step_cap[b, i])
        _set3(w.y, b, i, q)


@ti.func
def slide_onto_bones(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(),
                     b, contact_eps, drift):
    """A node touching a bone at x is extrapolated along its surface (or crease)
    (after every y is set: bone ends move too; `bone_axes` at y first)."""
    for i in range(s.x.shape[1]):
        if m.fixed[i] == 0 and m.can_contact[i] != 0:
            q = _place(w.y, w, b, i, _get3(w.y, b, i), s.contact_bone[b, i, 0],
                       s.contact_bone[b, i, 1], m.bones, p.bone_r, m.bones.shape[0],
                       s.contact_bone, s.contact_t, s.contact_n, contact_eps, drift)
            _set3(w.y, b, i, q)


@ti.func
def string_paths(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b,
                 straight_floor, path_iter, has_toe: ti.template()):
    """Every string one element: its shortest path (kernels/paths.py), one tension
    from its length, pulling its two end nodes along the path's tangents there
    (the length's gradient)."""
    for k in range(m.strs.shape[0]):
        e0 = m.strs[k, 0]
        if m.kind[e0] == STRING:
            _string_forces(w.y, b, k, e0, m.strs[k, 1], m.strs, w.own, m.toe_strain,
                           m.toe_shape, s.bridge_x, s.bridge_n, w.trial, s.stick, w.pc_int,
                           w.pc_n, w.pc_num, w.pc_dir, w.path_res, w.tension, w.fe, w.fe_end,
                           w.ke, w.ke_end, m.bones, p.bone_r, straight_floor, path_iter,
                           has_toe)


@ti.func
def element_forces(m: ti.template(), p: ti.template(), w: ti.template(), b,
                   exact_strings: ti.template(), has_toe: ti.template()):
    """Each straight element's tension (tension-only for strings; two-sided for
    rods and bones), its force on its first node and its stiffness block."""
    for e in range(m.ends.shape[0]):
        if not (exact_strings and m.kind[e] == STRING):
            d = _get3(w.y, b, m.ends[e, 1]) - _get3(w.y, b, m.ends[e, 0])
            length = d.norm()
            n = d / ti.max(length, 1e-30)
            k = p.k_axial[b, e]
            t = 0.0
            dt = k
            if ti.static(has_toe):
                t, dt = element_tension_and_stiffness(length, p.rest[b, e], k,
                                                      m.kind[e] == STRING,
                                                      m.toe_strain[e], m.toe_shape[e])
            else:
                t = element_tension(length, p.rest[b, e], k, m.kind[e] == STRING)
            w.tension[b, e] = t
            _set3(w.fe, b, e, t * n)
            # the step's stiffness; a slack string keeps its material part
            # (slack_scale 1): no over-shoot when it tightens, no slack↔taut
            # limit cycles
            kb = element_stiffness(n, ti.max(length, 1e-30), t, dt, t <= 0.0, 1.0, True)
            for c in ti.static(range(6)):
                w.ke[b, e, c] = kb[c]
            if ti.static(exact_strings):
                _set3(w.fe_end, b, e, -t * n)
                for c in ti.static(range(6)):
                    w.ke_end[b, e, c] = kb[c]


@ti.func
def gather(m: ti.template(), p: ti.template(), w: ti.template(), b,
           exact_strings: ti.template()):
    """Each node gathers (CSR, no atomics) its load and its elements' forces and
    stiffness blocks, plus the stiffness floor."""
    for i in range(w.y.shape[1]):
        f = _get3(p.load, b, i)
        kk = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        for j in range(m.inc_ptr[i], m.inc_ptr[i + 1]):
            e = m.inc_elem[j]
            if ti.static(exact_strings):
                if m.inc_sign[j] > 0.0:
                    f += _get3(w.fe, b, e)
                    kk += _get6(w.ke, b, e)
                else:
                    f += _get3(w.fe_end, b, e)
                    kk += _get6(w.ke_end, b, e)
            else:
                f += m.inc_sign[j] * _get3(w.fe, b, e)
                kk += _get6(w.ke, b, e)
        for c in ti.static((XX, YY, ZZ)):  # a node with nothing taut around it
            kk[c] += p.k_floor[b, i]
        _set3(w.force, b, i, f)
        for c in ti.static(range(6)):
            w.knode[b, i, c] = kk[c]


@ti.func
def bone_pressure(m: ti.template(), w: ti.template(), b):
    """Each exact string's wrapped piece presses its bone: −T (dir_p + dir_q), to
    the bone's end nodes by the lever rule."""
    for k in range(m.strs.shape[0]):
        e0 = m.strs[k, 0]
        if m.kind[e0] == STRING:
            for j in range(w.pc_n[b, k] + 1):
                c = w.pc_int[b, k, j, 0]
                if c >= 0:
                    push = w.tension[b, e0] * vec3(
                        w.pc_dir[b, k, j, 0] + w.pc_dir[b, k, j, 3],
                        w.pc_dir[b, k, j, 1] + w.pc_dir[b, k, j, 4],
                        w.pc_dir[b, k, j, 2] + w.pc_dir[b, k, j, 5])
                    lw = lever_weights(w.pc_num[b, k, j, 1])
                    ia = m.bones[c, 0]
                    ib = m.bones[c, 1]
                    _set3(w.force, b, ia, _get3(w.force, b, ia) - lw[0] * push)
                    _set3(w.force, b, ib, _get3(w.force, b, ib) - lw[1] * push)


@ti.func
def contact(m: ti.template(), s: ti.template(), w: ti.template(), b,
            has_planes: ti.template()):
    """Frictionless contact: each touching node's contact forces λ ≥ 0 on its (up
    to two) bone normals, the least unbalanced force (NNLS); each bone takes its
    share by the lever rule."""
    for i in range(w.y.shape[1]):
        _set3(w.contact_force, b, i, vec3(0.0))
        s.contact_lam[b, i, 0] = 0.0
        s.contact_lam[b, i, 1] = 0.0
        c0 = s.contact_bone[b, i, 0]
        c1 = s.contact_bone[b, i, 1]
        if c0 >= 0 and m.fixed[i] == 0:
            n0 = vec3(s.contact_n[b, i, 0], s.contact_n[b, i, 1], s.contact_n[b, i, 2])
            n1 = vec3(s.contact_n[b, i, 3], s.contact_n[b, i, 4], s.contact_n[b, i, 5])
            f = _get3(w.force, b, i)
            m0 = n0
            m1 = n1
            fp = f
            if ti.static(has_planes):  # the plane takes its normal part
                pn = _get3s(m.plane_n, i)
                m0 = tangential(m0, pn)
                m1 = tangential(m1, pn)
                fp = tangential(fp, pn)
            lam0, lam1 = contact_forces(fp, m0, m1, c1 >= 0)
            s.contact_lam[b, i, 0] = lam0
            s.contact_lam[b, i, 1] = lam1
            _set3(w.contact_force, b, i, lam0 * n0 + lam1 * n1)
            for j in ti.static(range(2)):  # the bones take it by the lever rule
                cs = s.contact_bone[b, i, j]
                lam = s.contact_lam[b, i, j]
                if cs >= 0 and lam > 0.0:
                    cf = lam * vec3(s.contact_n[b, i, 3 * j], s.contact_n[b, i, 3 * j + 1],
                                    s.contact_n[b, i, 3 * j + 2])
                    lw = lever_weights(s.contact_t[b, i, j])
                    ia = m.bones[cs, 0]
                    ib = m.bones[cs, 1]
                    _set3(w.force, b, ia, _get3(w.force, b, ia) - lw[0] * cf)
                    _set3(w.force, b, ib, _get3(w.force, b, ib) - lw[1] * cf)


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
        pn = _get3s(m.plane_n, i)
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
            r = _get3(w.force, b, i)
            if ti.static(has_bones):
                r += _get3(w.contact_force, b, i)
            if ti.static(has_planes):
                pn = _get3s(m.plane_n, i)
                if pn.dot(pn) > 0.0:
                    r = tangential(r, pn)
            K0 = unpack_sym3(_get6(w.knode, b, i))
            K, crease, press0, press1 = _held_stiffness(m, s, b, i, K0,
                                                        K0[0, 0] + K0[1, 1] + K0[2, 2],
                                                        has_bones, has_planes)
            res = ti.max(res, r.dot(r))  # squared until the end
            d = vec3(0.0)
            if crease.dot(crease) > 0.0:
                d = (crease.dot(r) / (crease.dot(K @ crease))) * crease
                if ti.static(has_planes):   # plane and two bones: held
                    pn = _get3s(m.plane_n, i)
                    if pn.dot(pn) > 0.0:
                        d = vec3(0.0)
            else:
                d = solve_sym3(K, r)
            q = _get3(w.y, b, i) + alpha * capped(d, p.step_cap[b, i])
            if ti.static(has_planes):
                pn = _get3s(m.plane_n, i)
                if pn.dot(pn) > 0.0:
                    q = project_to_plane(q, _get3s(m.plane_p, i), pn)
            if ti.static(has_bones):
                if m.can_contact[i] != 0:
                    # slide on the bones it presses on; a bone the trial step
                    # enters joins its contact set (`_place`)
                    q = _place(w.y, w, b, i, q, press0, press1, m.bones, p.bone_r,
                               m.bones.shape[0], s.contact_bone, s.contact_t, s.contact_n,
                               contact_eps, drift)
            vi = q - _get3(s.x, b, i)
            power += r.dot(vi)
            _set3(s.v, b, i, vi)
            _set3(s.x, b, i, q)
    return ti.sqrt(res), power


@ti.func
def path_residual(m: ti.template(), w: ti.template(), b, res):
    """The residual with each exact string's bridge points: a point off its
    shortest path is a massless point with the unbalanced force T |∇L|."""
    for k in range(m.strs.shape[0]):
        if m.kind[m.strs[k, 0]] == STRING:
            res = ti.max(res, w.tension[b, m.strs[k, 0]] * w.path_res[b, k])
    return res


@ti.func
def stop_at_y(m: ti.template(), s: ti.template(), w: ti.template(), b, res, tol_b):
    """Stop at y, where the residual was measured (undo the step): a network at
    rest keeps no momentum, one cut short keeps it for a warm start."""
    for i in range(s.x.shape[1]):
        if m.fixed[i] == 0:
            q = _get3(w.y, b, i)
            if res <= tol_b:
                _set3(s.v, b, i, vec3(0.0))
            else:
                _set3(s.v, b, i, _get3(s.v, b, i) - (_get3(s.x, b, i) - q))
            _set3(s.x, b, i, q)


@ti.kernel
def relax(m: ModelArrays, p: ParamArrays, s: StateArrays, w: Scratch, max_iter: ti.i32,
          final: ti.i32, alpha: float, beta_max: float, momentum: ti.i32, init_contacts: ti.i32,
          contact_eps: float, straight_floor: float, path_iter: ti.i32,
          exact_strings: ti.template(), has_bones: ti.template(), has_planes: ti.template(),
          has_toe: ti.template(), grain: ti.template()):
    """Relax networks ``b`` with ``s.done[b] == 0`` for up to ``max_iter`` sweeps.

    ``final`` = 0 marks a chunk that a callback interrupts: its last sweep (index
    ``max_iter``) is applied like the others, so chunked and unchunked runs take
    the same sweeps; the final launch stops at the evaluated point instead.

    ``grain`` (compile-time): iterations of the parallel loop per network.
    Taichi 1.7's CPU backend hands a range-for out to its threads in blocks of
    at least 512 iterations (whatever ``loop_config`` says), so with one
    iteration per network a batch of fewer than ~1000 networks ran on one
    core; with ``grain = CPU_GRAIN`` every network is its own block (the idle
    iterations cost a compare).  On GPUs ``grain = 1``.

    ``exact_strings`` / ``has_bones`` / ``has_planes`` / ``has_toe``
    (compile-time) pick the string model and drop the contact, plane and toe-law
    code for networks without them (e.g. GA lattices).  ``path_iter``: inner
    iterations of each exact string's path per sweep; ``straight_floor``: the
    floor of a wrapped string's straight end in its stiffness (× the radius).
    """
    for slot in range(s.x.shape[0] * grain):
        b = slot // grain
        if slot % grain == 0 and s.done[b] == 0:
            # how far the bones' ends have moved (mm; `_place`'s skin), kept
            # across a callback's launches in the row after the bones' axes
            drift = w.axis[b, m.bones.shape[0], 0]
            if ti.static(has_bones):
                if init_contacts != 0:
                    drift += bone_axes(m, s.x, w, b)
                    start_contacts(m, p, s, w, b, contact_eps, drift)
            # per-network counters live in registers until the network stops:
            # neighbouring networks share cache lines, and run on other threads
            k_count = s.kcount[b]
            n_iter = s.iters[b]
            tol_b = p.tol[b]
            for it in range(max_iter + 1):
                beta = 0.0
                if momentum != 0:
                    beta = nesterov_beta(k_count, beta_max)
                extrapolate(m, p, s, w, b, beta)
                if ti.static(has_bones):   # the bones' axes stay at y through the step
                    drift += bone_axes(m, w.y, w, b)
                    slide_onto_bones(m, p, s, w, b, contact_eps, drift)
                if ti.static(exact_strings):
                    string_paths(m, p, s, w, b, straight_floor, path_iter, has_toe)
                element_forces(m, p, w, b, exact_strings, has_toe)
                gather(m, p, w, b, exact_strings)
                if ti.static(has_bones and exact_strings):
                    bone_pressure(m, w, b)
                if ti.static(has_bones):
                    contact(m, s, w, b, has_planes)
                res, power = step(m, p, s, w, b, alpha, contact_eps, drift, has_bones, has_planes)
                if ti.static(exact_strings):
                    res = path_residual(m, w, b, res)
                # ---- stop rule ---------------------------------------------
                if it == max_iter and final == 0 and not converged(res, tol_b):
                    # the end of a chunk (a callback follows): keep the step and the
                    # momentum, so the next launch continues the same trajectory
                    s.residual[b] = res
                    k_count = momentum_count(k_count, power)
                    s.kcount[b] = k_count
                    s.iters[b] = n_iter + 1
                    w.axis[b, m.bones.shape[0], 0] = drift
                    break
                if converged(res, tol_b) or it == max_iter:
                    s.residual[b] = res
                    if converged(res, tol_b):
                        s.done[b] = 1
                        k_count = 0
                    s.kcount[b] = k_count
                    s.iters[b] = n_iter
                    stop_at_y(m, s, w, b, res, tol_b)
                    w.axis[b, m.bones.shape[0], 0] = drift
                    break
                k_count = momentum_count(k_count, power)
                n_iter += 1

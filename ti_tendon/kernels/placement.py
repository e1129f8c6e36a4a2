"""Holding nodes outside the bones (frictionless contact's geometry), for the
relaxation kernel (`ti_tendon.kernels.relax`): each bone's axis once per sweep
(`bone_axes`), a cheap distance test from it, each node's *skin* (the clearance
that lets a node skip the bones it cannot reach), and `place` — a point put
back outside every capsule, on its surface or on the crease of two, with its
contact set recorded.  Units: mm.

The active set (issue 10) is up to two bones per node, kept in the `State`
(``contact_bone`` (B, N, 2)), so a warm start keeps it: a bone the trial step
enters joins the node's set; a node pressing on one bone steps in its tangent
plane and is put back on its surface, a node pressing on two steps along their
crease (the null space of both normals) and is put back on both surfaces
(`_onto_crease`).  (Held outside each bone separately, a node pressed into the
crease where two capsules meet was pushed back and forth and never converged.)
"""
import taichi as ti

from .access import get3, set3
from .contact import bone_gap, onto_bone_crease
from .physics import CYLINDER, vec3


@ti.func
def _gap(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), c):
    """`bone_gap` of point p and bone c of network b (its kind: ``bones[c, 2]``)."""
    t, n, dist = bone_gap(p, get3(x, b, bones[c, 0]), get3(x, b, bones[c, 1]), bone_r[b, c],
                          bones[c, 2])
    return t, n, dist


@ti.func
def bone_axes(m: ti.template(), x: ti.template(), w: ti.template(), b):
    """Each bone's axis at x for `_axis_distance_sq`: its first end a, a→b and
    1/|a→b|²; returns how far any bone end moved since the axes were last
    taken (mm; the bones' drift grows by it, for `place`'s skin).  Slot 7: the
    bone's kind (a cylinder's parameter is not clamped); a sphere's zero axis
    stores 1/|a→b|² as 1e300 (its t is 0, no 0/0)."""
    move = 0.0
    for c in range(m.bones.shape[0]):
        a = get3(x, b, m.bones[c, 0])
        ab = get3(x, b, m.bones[c, 1]) - a
        a_was = vec3(w.axis[b, c, 0], w.axis[b, c, 1], w.axis[b, c, 2])
        b_was = a_was + vec3(w.axis[b, c, 3], w.axis[b, c, 4], w.axis[b, c, 5])
        move = ti.max(move, (a - a_was).norm(), (a + ab - b_was).norm())
        for k in ti.static(range(3)):
            w.axis[b, c, k] = a[k]
            w.axis[b, c, 3 + k] = ab[k]
        w.axis[b, c, 6] = 1.0 / ti.max(ab.dot(ab), 1e-300)
        w.axis[b, c, 7] = m.bones[c, 2]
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
    t = _axis_t(axis, b, p, a, ab, c)
    d = p - a - t * ab
    return d.dot(d)


@ti.func
def _axis_t(axis: ti.template(), b, p, a, ab, c):
    """Bone c's axis parameter of p from its axis (`bone_axes`): clamped to
    [0, 1] but for a cylinder (`ti_tendon.physics.bone_parameter`)."""
    t = (p - a).dot(ab) * axis[b, c, 6]
    if axis[b, c, 7] != CYLINDER:
        t = ti.math.clamp(t, 0.0, 1.0)
    return t


@ti.func
def _onto_crease(x: ti.template(), b, p, bones: ti.template(), bone_r: ti.template(), c0, c1):
    """`onto_bone_crease` of point p and bones c0, c1 of network b."""
    return onto_bone_crease(p, get3(x, b, bones[c0, 0]), get3(x, b, bones[c0, 1]),
                            bone_r[b, c0], bones[c0, 2], get3(x, b, bones[c1, 0]),
                            get3(x, b, bones[c1, 1]), bone_r[b, c1], bones[c1, 2])


@ti.func
def _record(contact_bone: ti.template(), contact_t: ti.template(), contact_n: ti.template(),
            b, i, slot, c, t, n):
    """Node i's contact slot ``slot`` (0 or 1): bone c, its axis parameter t and
    outward normal n there."""
    contact_bone[b, i, slot] = c
    contact_t[b, i, slot] = t
    for k in ti.static(range(3)):
        contact_n[b, i, 3 * slot + k] = n[k]


@ti.func
def _skin_holds(w: ti.template(), b, i, p, drift):
    """Whether node i's skin (`place`) still keeps every bone outside its contact
    set beyond reach of the point p, the bones having drifted to ``drift``."""
    return (w.skin[b, i, 3] - (p - get3(w.skin, b, i)).norm()
            - (drift - w.skin[b, i, 4])) > 0.0


@ti.func
def place(x: ti.template(), w: ti.template(), b, i, p, keep0, keep1, bones: ti.template(),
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
        t = _axis_t(w.axis, b, p, a, ab, c)
        d = p - a - t * ab
        dist = d.norm()
        # within the skin even after the move onto the surface (|r − dist|)
        room = (w.skin[b, i, 3] - (p - get3(w.skin, b, i)).norm() - ti.abs(r - dist)
                - (drift - w.skin[b, i, 4]))
        if dist > 1e-12 * r and room > 0.0:
            n = d / dist
            q = p + (r - dist) * n
            _record(contact_bone, contact_t, contact_n, b, i, 0, c, t, n)
            contact_bone[b, i, 1] = -1
            fast = True
    if not fast:
        q = _place_scan(x, w, b, i, p, keep0, keep1, bones, bone_r, n_bones, contact_bone,
                        contact_t, contact_n, eps, drift)
    return q


@ti.func
def _place_scan(x: ti.template(), w: ti.template(), b, i, p, keep0, keep1, bones: ti.template(),
                bone_r: ti.template(), n_bones, contact_bone: ti.template(),
                contact_t: ti.template(), contact_n: ti.template(), eps, drift):
    """`place` in full: the bones tested (all, or within the skin only its set's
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
                    _record(contact_bone, contact_t, contact_n, b, i, s, c, t_on, n_on)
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
                    _record(contact_bone, contact_t, contact_n, b, i, s, c, t, n)
                    s += 1
                    recorded = True
            if not recorded and not on_bone:
                clear = ti.min(clear, ti.sqrt(d2) - reach)
    if not far_ok:   # a full pass: a new skin (none after a push: p moved under it)
        w.skin[b, i, 3] = -1.0
        if not pushed:
            w.skin[b, i, 3] = clear - 1e-9 * (1.0 + p.norm())
        set3(w.skin, b, i, p)
        w.skin[b, i, 4] = drift
        w.skin[b, i, 5] = contact_bone[b, i, 0]   # (bone indices, exact as floats)
        w.skin[b, i, 6] = contact_bone[b, i, 1]
    return p

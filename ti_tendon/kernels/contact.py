"""``ti.func`` building blocks of frictionless bone contact (one bone, or two at once
in a crease), used by the general relaxation kernel.  Units: mm, N.

A bone is an obstacle of a kind (`ti_tendon.physics` SHAPES: capsule, sphere,
cylinder): the points within ``radius`` of its axis points (`bone_parameter`).  A
node outside it is free; a node pressed onto it may slide on its surface
(frictionless: the bone pushes only along the outward normal); a node pressed
into the concave crease where two capsules meet is held by both, each pushing
along its own normal with a force ≥ 0 — a 2-variable non-negative least
squares (`contact_forces`).
"""
import taichi as ti

from .physics import CAPSULE, bone_parameter

vec3 = ti.math.vec3


@ti.func
def capsule_gap(p, a, b, radius):
    """(t, n, dist): the axis parameter of the capsule point closest to p, the
    outward unit normal there, and p's distance from the axis (mm); a point on
    the axis leaves along a perpendicular."""
    return bone_gap(p, a, b, radius, CAPSULE)


@ti.func
def bone_gap(p, a, b, radius, kind):
    """`capsule_gap` for an obstacle of ``kind`` (`ti_tendon.physics` SHAPES: its
    axis parameter from `bone_parameter`; a sphere's centre leaves along x)."""
    ab = b - a
    t = bone_parameter(p, a, b, kind)
    d = p - (a + t * ab)
    dist = d.norm()
    n = vec3(0.0)
    if dist > 1e-12 * radius:
        n = d / dist
    else:  # on the axis: leave along any perpendicular
        perp = ab.cross(vec3(1.0, 0.0, 0.0))
        if perp.norm() < 1e-6 * ab.norm():
            perp = ab.cross(vec3(0.0, 1.0, 0.0))
        if perp.norm() <= 0.0:   # (a sphere's centre)
            perp = vec3(1.0, 0.0, 0.0)
        n = perp.normalized()
    return t, n, dist


@ti.func
def onto_crease(p, a0, b0, r0, a1, b1, r1):
    """The point near p on both capsule surfaces (a0–b0, r0) and (a1–b1, r1), their
    crease (`onto_bone_crease` of two capsules)."""
    return onto_bone_crease(p, a0, b0, r0, CAPSULE, a1, b1, r1, CAPSULE)


@ti.func
def onto_bone_crease(p, a0, b0, r0, k0, a1, b1, r1, k1):
    """The point near p on both obstacle surfaces (a0–b0, r0, kind k0) and (a1–b1,
    r1, kind k1), their crease: Newton steps on the two distance constraints, each
    the least-norm correction p -= Jᵀ(J Jᵀ)⁻¹ g with J the two normals (quadratic
    convergence; 4 steps reach rounding from a sweep's step away).  Parallel
    normals: onto the first surface."""
    q = p
    for _step in range(4):   # (not `_`: the loop index would clash with unpacked names)
        t0, n0, d0 = bone_gap(q, a0, b0, r0, k0)
        t1, n1, d1 = bone_gap(q, a1, b1, r1, k1)
        g0 = d0 - r0
        g1 = d1 - r1
        c = n0.dot(n1)
        det = 1.0 - c * c
        if det > 1e-9:
            q -= ((g0 - c * g1) / det) * n0 + ((g1 - c * g0) / det) * n1
        else:
            q -= g0 * n0
    return q


@ti.func
def contact_forces(f, n0, n1, two):
    """Contact forces (λ0, λ1) ≥ 0 along the normals n0, n1 that leave the least
    unbalanced force |f + λ0 n0 + λ1 n1| (a 2-variable NNLS: the KKT point among
    the active sets {both}, {0}, {1}, {}); ``two`` false: n0 only."""
    l0 = ti.max(0.0, -f.dot(n0) / n0.dot(n0))
    l1 = 0.0
    if two:
        a00 = n0.dot(n0)
        a11 = n1.dot(n1)
        a01 = n0.dot(n1)
        b0 = -f.dot(n0)
        b1 = -f.dot(n1)
        det = a00 * a11 - a01 * a01
        both = False
        if det > 1e-9 * a00 * a11:
            x0 = (a11 * b0 - a01 * b1) / det
            x1 = (a00 * b1 - a01 * b0) / det
            if x0 > 0.0 and x1 > 0.0:
                l0 = x0
                l1 = x1
                both = True
        if not both:
            c0 = ti.max(0.0, b0 / a00)
            c1 = ti.max(0.0, b1 / a11)
            r0 = f + c0 * n0
            r1 = f + c1 * n1
            ok0 = r0.dot(n1) >= 0.0   # with n0 alone, not pressing into n1
            ok1 = r1.dot(n0) >= 0.0
            if ok0 and (not ok1 or r0.dot(r0) <= r1.dot(r1)):
                l0 = c0
                l1 = 0.0
            elif ok1:
                l0 = 0.0
                l1 = c1
            else:  # (rounding) the smaller residual
                if r0.dot(r0) <= r1.dot(r1):
                    l0 = c0
                    l1 = 0.0
                else:
                    l0 = 0.0
                    l1 = c1
    return l0, l1

"""``ti.func`` building blocks of the node pass: the block-Jacobi step, its
constraints and the convergence test (the relaxation kernels are made of them).

Units: mm, N, N/mm.  Conventions: ``K`` is a node's 3×3 stiffness (the sum of
its elements' blocks, `ti_tendon.kernels.physics.element_stiffness`), ``r``
the unbalanced force on it (loads + element forces + contact), ``cap`` the
largest step a node may take (mm).
"""
import taichi as ti

from .physics import solve_sym2, solve_sym3

mat3 = ti.math.mat3


@ti.func
def capped_step(K, r, cap):
    """The block-Jacobi step K⁻¹ r (mm), shortened to length ``cap`` if longer."""
    step = solve_sym3(K, r)
    sn2 = step.dot(step)
    if sn2 > cap * cap:   # squared norms: a square root only when capping
        step *= cap / ti.sqrt(sn2)
    return step


@ti.func
def capped_step2(kxx, kyy, kxy, r, cap):
    """`capped_step` for 2 DOFs: [[kxx, kxy], [kxy, kyy]]⁻¹ r, capped (vec2)."""
    step = solve_sym2(kxx, kyy, kxy, r)
    sn2 = step.dot(step)
    if sn2 > cap * cap:
        step *= cap / ti.sqrt(sn2)
    return step


@ti.func
def capped(v, cap):
    """``v`` shortened to length ``cap`` if longer (momentum, steps)."""
    n2 = v.dot(v)
    out = v
    if n2 > cap * cap:
        out = v * (cap / ti.sqrt(n2))
    return out


@ti.func
def restrict_to_plane(K, n, scale):
    """K restricted to the plane ⟂ unit n, made invertible along n:
    P K P + scale n nᵀ with P = I − n nᵀ (a node held to a plane or pressed onto
    a bone moves in its tangent plane; ``scale`` ~ trace K keeps it conditioned)."""
    P = mat3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) - n.outer_product(n)
    return P @ K @ P + scale * n.outer_product(n)


@ti.func
def tangential(r, n):
    """The part of force r in the plane ⟂ unit n (what a frictionless support leaves)."""
    return r - r.dot(n) * n


@ti.func
def project_to_plane(p, point, n):
    """Closest point to p on the plane through ``point`` with unit normal n."""
    return p - (p - point).dot(n) * n


@ti.func
def nesterov_beta(k_count, beta_max):
    """Nesterov's momentum factor k/(k + 3) after k steps since the last restart, capped."""
    kc = ti.cast(k_count, float)
    return ti.min(kc / (kc + 3.0), beta_max)


@ti.func
def momentum_count(k_count, power):
    """The steps since the last restart after this one: 0 where the unbalanced
    force opposed the motion (power < 0, the gradient restart), else one more."""
    return ti.select(power < 0.0, 0, k_count + 1)


@ti.func
def converged(residual, tol):
    """The convergence test: the largest unbalanced force on a free DOF ≤ tol (N)."""
    return residual <= tol

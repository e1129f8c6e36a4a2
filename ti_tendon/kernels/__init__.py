"""Taichi building blocks for your own kernels: the same ``ti.func``s the
package's kernels are made of (not copies), each tested against its NumPy
twin in `ti_tendon.physics` or against its contract (tests/test_physics.py,
tests/test_kernels_api.py).  Units: mm, N, MPa; N/mm for stiffness.

Element law (`ti_tendon.kernels.physics`):
  element_tension(L, L0, k, is_string) -> T
      linear law T = k (L − L0), k = EA/L0; 0 for a slack string.
  element_tension_and_stiffness(L, L0, k, is_string, toe_strain, toe_shape) -> (T, dT/dL)
      the linear law, or the toe law where toe_strain > 0.
  element_energy(L, L0, k, is_string, toe_strain, toe_shape) -> ∫ T dL (N·mm)
  element_stiffness(n, L, T, dT/dL, is_slack, slack_scale, positive_geometric) -> 6 numbers
      the packed block k' n nᵀ + T/L (I − n nᵀ) in SYM3_SLOTS order (XX, YY, ZZ, XY, XZ, YZ).
  unpack_sym3(p) -> mat3;  solve_sym3(K, r) -> K⁻¹ r;  solve_sym2(kxx, kyy, kxy, r)
Bones (capsules) and supports:
  capsule_parameter(p, a, b) -> t ∈ [0, 1] of the closest point of segment a–b
  capsule_surface_point(p, a, b, radius) -> closest point on the capsule surface
  lever_weights(t) -> (1 − t, t): shares of a force on the axis for the bone's ends
  tangential(r, n), project_to_plane(p, point, n), restrict_to_plane(K, n, scale)
Frictionless contact (`ti_tendon.kernels.contact`):
  capsule_gap(p, a, b, radius) -> (t, n, dist): axis parameter, outward normal, distance
  onto_crease(p, a0, b0, r0, a1, b1, r1) -> the point near p on both capsule surfaces
  contact_forces(f, n0, n1, two) -> (λ0, λ1) ≥ 0 leaving the least |f + λ0 n0 + λ1 n1|
Node step and convergence (`ti_tendon.kernels.node`):
  capped_step(K, r, cap), capped_step2(kxx, kyy, kxy, r, cap): block-Jacobi step, capped
  capped(v, cap);  nesterov_beta(k, beta_max);  converged(residual, tol)
Constants: STRING, ROD, BONE (element kinds), XX … YZ (packed slots), TOE_STRAIN,
TOE_SHAPE (toe-law defaults).

The package's own kernels (`relax`, `planar`, `newton`) are in the modules of the
same names; examples/custom_kernel.py writes a relaxation of its own from these.
"""
from .contact import capsule_gap, contact_forces, onto_crease
from .node import (capped, capped_step, capped_step2, converged, nesterov_beta,
                   project_to_plane, restrict_to_plane, tangential)
from .physics import (BONE, ROD, STRING, TOE_SHAPE, TOE_STRAIN, XX, XY, XZ, YY, YZ, ZZ,
                      capsule_parameter, capsule_surface_point, element_energy,
                      element_stiffness, element_tension, element_tension_and_stiffness,
                      lever_weights, solve_sym2, solve_sym3, unpack_sym3)

__all__ = [
    # element law
    "element_tension", "element_tension_and_stiffness", "element_energy",
    "element_stiffness", "unpack_sym3", "solve_sym3", "solve_sym2",
    # bones and supports
    "capsule_parameter", "capsule_surface_point", "lever_weights",
    "tangential", "project_to_plane", "restrict_to_plane",
    # frictionless contact, one bone or two (a crease)
    "capsule_gap", "onto_crease", "contact_forces",
    # node step and convergence
    "capped_step", "capped_step2", "capped", "nesterov_beta", "converged",
    # constants
    "STRING", "ROD", "BONE", "XX", "YY", "ZZ", "XY", "XZ", "YZ", "TOE_STRAIN", "TOE_SHAPE",
]

"""Taichi building blocks for your own kernels: the same ``ti.func``s the
package's kernels are made of (not copies), each tested against its NumPy
twin in `ti_tendon.physics` or against its contract (tests/test_physics.py,
tests/test_kernels_api.py).  Units: mm, N, MPa; N/mm for stiffness.

Start-up:
  init(arch="cpu", precision="f64")
      start Taichi before launching a kernel of your own (the package's `solve` does
      it for itself); the same start-up as ``ti_tendon.solve(..., arch=, precision=)``
      (`ti_tendon.runtime.ensure`), quiet, with Taichi's offline kernel cache.  A
      kernel launched before any start-up raises `NotInitialisedError`, one line.

Element law (`ti_tendon.kernels.physics`):
  element_tension(L, L0, k, is_string) -> T
      linear law T = k (L − L0), k = EA/L0; 0 for a slack string.
  element_tension_and_stiffness(length, rest_length, k_axial, is_string, law,
                                params) -> (T, dT/dL)
      the element's law: kind ``law`` (LINEAR or TOE) with ``params`` a vector of
      LAW_SLOTS numbers in the order `ti_tendon.physics.LAWS` names them (the toe
      law: toe strain, e.g. TOE_STRAIN = 0.03, and shape, TOE_SHAPE = 3; the linear
      law ignores them); is_string: tension-only (True) or two-sided like a rod
      (False).  Keyword names work inside a kernel.
  element_energy(L, L0, k, is_string, law, params) -> ∫ T dL (N·mm)
  element_stiffness(n, length, tension, k_axial, is_slack, slack_scale,
                    positive_geometric) -> 6 numbers
      the packed block k' n nᵀ + T/L (I − n nᵀ) in SYM3_SLOTS order (XX, YY, ZZ, XY, XZ, YZ);
      k_axial is dT/dL (N/mm), k' = slack_scale·k_axial where is_slack (the relaxation
      keeps a slack string's full stiffness: 1.0), positive_geometric (compile-time
      bool) clamps T ≥ 0 in the geometric term.
  unpack_sym3(p) -> mat3;  solve_sym3(K, r) -> K⁻¹ r;  solve_sym2(kxx, kyy, kxy, r)
Bones (capsules) and supports:
  capsule_parameter(p, a, b) -> t ∈ [0, 1] of the closest point of segment a–b
  capsule_surface_point(p, a, b, radius) -> closest point on the capsule surface
  lever_weights(t) -> (1 − t, t): shares of a force on the axis for the bone's ends
  bone_parameter(p, a, b, kind) -> t of the closest axis point of an obstacle of kind
    (CAPSULE, SPHERE, CYLINDER: clamped to [0, 1], a sphere's zero axis 0, unclamped)
  bone_axis(kind, p, q, a, b, r) -> (a', b', t0, t1): the capsule that stands for the
    obstacle in the wrap of segment p → q, and its ends' parameters on a–b
  tangential(r, n), project_to_plane(p, point, n), restrict_to_plane(K, n, scale)
Frictionless contact (`ti_tendon.kernels.contact`):
  capsule_gap(p, a, b, radius) -> (t, n, dist): axis parameter, outward normal, distance
  onto_crease(p, a0, b0, r0, a1, b1, r1) -> the point near p on both capsule surfaces
  bone_gap(p, a, b, radius, kind), onto_bone_crease(p, a0, b0, r0, k0, a1, b1, r1, k1):
    the same for obstacles of any kind
  contact_forces(f, n0, n1, two) -> (λ0, λ1) ≥ 0 leaving the least |f + λ0 n0 + λ1 n1|
Node step and convergence (`ti_tendon.kernels.node`):
  capped_step(K, r, cap), capped_step2(kxx, kyy, kxy, r, cap): block-Jacobi step, capped
  capped(v, cap);  nesterov_beta(k, beta_max);  converged(residual, tol)
Constants: STRING, ROD, BONE (element kinds), CAPSULE, SPHERE, CYLINDER (obstacle
kinds, `Model.bone_kind`), XX … YZ (packed slots), LINEAR, TOE
(law kinds), LAW_SLOTS (parameters per law), TOE_STRAIN, TOE_SHAPE (toe-law defaults).

The package's own kernels (`relax`, `planar`, `newton`) are in the modules of the
same names; examples/custom_kernel.py writes a relaxation of its own from these.
"""
from ..errors import BackendError
from ..runtime import quick_decorators

quick_decorators()   # before the kernels' modules below decorate their functions
from .contact import (bone_gap, capsule_gap, contact_forces, onto_bone_crease,  # noqa: E402
                      onto_crease)
from .node import (capped, capped_step, capped_step2, converged, nesterov_beta,  # noqa: E402
                   project_to_plane, restrict_to_plane, tangential)
from .physics import (BONE, CAPSULE, CYLINDER, LAW_SLOTS, LINEAR, ROD, SPHERE,  # noqa: E402
                      STRING, TOE, TOE_SHAPE, TOE_STRAIN, XX, XY, XZ, YY, YZ, ZZ, bone_axis,
                      bone_parameter, capsule_parameter, capsule_surface_point, element_energy,
                      element_stiffness, element_tension, element_tension_and_stiffness,
                      lever_weights, solve_sym2, solve_sym3, unpack_sym3)



class NotInitialisedError(BackendError):
    """A Taichi kernel was launched before Taichi was started: one line, telling
    how (`init`, or ``ti.init``).  An `InputError`, so the CLI reports it with
    exit status 2; also a ``RuntimeError``."""


def init(arch: str = "cpu", precision: str = "f64") -> None:
    """Start Taichi for your own kernels: ``arch`` one of 'cpu', 'cuda', 'vulkan',
    'metal', 'gpu'; ``precision`` 'f64' or 'f32' (Taichi's default float: what ``float``
    annotations and float literals in a kernel mean).  Does nothing when Taichi already
    runs with these settings; an arch this machine does not have raises
    `ti_tendon.errors.BackendError` (one line).  The same start-up `ti_tendon.solve`
    uses (`ti_tendon.runtime.ensure`), so kernels of yours and the package's share
    one Taichi runtime."""
    from .. import runtime
    runtime.ensure(arch, precision)


_UNINIT_MESSAGE = ("a Taichi kernel was launched before Taichi was started: call "
                   "ti_tendon.kernels.init(arch=\"cpu\", precision=\"f64\") (or ti.init) first")


def _guard_uninitialised_launch() -> None:
    """Make a kernel launched before ``ti.init`` raise `NotInitialisedError` (one
    line) instead of Taichi 1.7's "Please call init() first" buried under an
    AttributeError from its own error handler.  Wraps Taichi's
    ``PyTaichi.materialize`` (called at every kernel launch) once per process."""
    from ..runtime import import_taichi

    import_taichi()
    from taichi.lang import impl

    original = impl.PyTaichi.materialize
    if getattr(original, "_ti_tendon_guard", False):
        return

    def materialize(self, *args, **kwargs):
        if getattr(self, "prog", None) is None:
            raise NotInitialisedError(_UNINIT_MESSAGE)
        return original(self, *args, **kwargs)

    materialize._ti_tendon_guard = True
    impl.PyTaichi.materialize = materialize


_guard_uninitialised_launch()

__all__ = [
    # start-up
    "init", "NotInitialisedError",
    # element law
    "element_tension", "element_tension_and_stiffness", "element_energy",
    "element_stiffness", "unpack_sym3", "solve_sym3", "solve_sym2",
    # bones and supports
    "capsule_parameter", "capsule_surface_point", "lever_weights", "bone_parameter",
    "bone_axis",
    "tangential", "project_to_plane", "restrict_to_plane",
    # frictionless contact, one bone or two (a crease)
    "capsule_gap", "onto_crease", "contact_forces", "bone_gap", "onto_bone_crease",
    # node step and convergence
    "capped_step", "capped_step2", "capped", "nesterov_beta", "converged",
    # constants
    "STRING", "ROD", "BONE", "XX", "YY", "ZZ", "XY", "XZ", "YZ", "LINEAR", "TOE",
    "LAW_SLOTS", "TOE_STRAIN", "TOE_SHAPE", "CAPSULE", "SPHERE", "CYLINDER",
]

"""An independent oracle for exact strings: shortest paths over capsules and
network equilibria by constrained minimum potential energy (NumPy/SciPy).

A string's path is a fine polyline ``a = p_0, p_1 … p_n, p_{n+1} = b`` (N =
n + 1 pieces) whose *pieces* are kept outside every capsule (segment-to-axis
distance ≥ radius, so the polyline is circumscribed about the curved parts and
a straight piece leaving a bone is tangent to it).  Its length is the energy
length ``L̃ = √(N Σ |p_{i+1} − p_i|²)`` (≥ the polyline's length, equal when
the pieces are equal): minimising L̃ gives the discrete geodesic with evenly
spaced points — strictly convex in the spacing, so points neither slide
freely along straight pieces nor migrate — and L̃ converges to the exact
length as h².  Each refinement inserts the midpoint of every piece (h halves
exactly; halves of clear pieces are clear) and the last two levels are
extrapolated in h² (Richardson).  What is left is a grid-phase error where a
path touches down or lifts off (which piece holds the tangent point), ~h³,
so accuracy comes from refinement as much as from extrapolation.

One primal–dual interior-point method does every minimisation: a log barrier
on every piece–capsule and contact-node–capsule gap, sparse Newton steps
(the Hessian of the Lagrangian, with the pieces' gap curvature by central
differences of the analytic gradient, or without it when that step fails),
Levenberg damping, a per-point trust region, Armijo backtracking on the
barrier function; each string's axial stiffness k ∇L̃ ∇L̃ᵀ enters by Woodbury,
the Newton matrix staying sparse.  `shortest_path` minimises one polyline's
L̃; `solve_network` minimises Π = Σ W(L̃) − Σ F·x over the free nodes *and*
every string's polyline points at once: a string has one length and one
tension T = W′(L̃), and its force on an end node is T along its end piece.

It shares no code with the kernels or with `ti_tendon.wrapping.wrapped_segment`
(which it checks); from `ti_tendon.physics` it takes the element law only.
Units: mm, N, N·mm for energies.

The package: `geometry` (gaps, push-out), `interior` (the minimiser),
`network` (paths and networks), and `fine` — a second, finer path oracle
(an inscribed polyline of up to 2,048 pieces by active-set SQP, Richardson
in h², ~1e-8 mm) and `NetworkCheck`, which tests a kernel's answer against
it (the residual of its nodes under the oracle's lengths and tangents, and
the oracle's own equilibrium from there): this module's joint minimisation
is not reliable past ~127 points a string, and its discretisation error on
the flexed finger (~0.05–0.4 N) was as large as a 1e-3 check of it.
"""
from .fine import NetworkCheck, fine_path
from .geometry import outside_capsules, segment_capsule_gap
from .network import shortest_path, solve_network

__all__ = ["shortest_path", "solve_network", "segment_capsule_gap", "outside_capsules",
           "fine_path", "NetworkCheck"]

"""The exact-string oracle (`ti_tendon.oracle`) against closed forms worked
out here by hand — not with `ti_tendon.wrapping.wrapped_segment`, which the
oracle exists to check.

Paths: tangent–great-circle–tangent over a sphere, the same in the cross
section of a cylinder (with an axial rise: the unrolled straight line
√(H² + Δz²)), a chord that misses, a capsule's end cap and its cylinder, two
cylinders in series.  Networks: a string over a bone with a hanging load (its
tension equals the load, the free end hangs below the lift-off point), a V of
two strings against `ti_tendon.reference.solve_reference`, and (with
``TI_TENDON_SLOW=1``) a finger case.  Units: mm, N.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from ti_tendon import ModelBuilder
from ti_tendon.model import STRING
from ti_tendon.oracle import outside_capsules, shortest_path, solve_network
from ti_tendon.reference import solve_reference

LENGTH_TOL = 1e-5      # mm: the extrapolated limit (finest level 255 points) against a closed form


def tangent_arc_tangent(a, b, centre, r):
    """Length of the shortest path from a to b round a sphere (or, in its
    cross-section, a cylinder) of radius r: the two tangent lines and the arc
    between their tangent points (a, b, centre in the arc's plane or 3-D)."""
    pa, pb = np.asarray(a, float) - centre, np.asarray(b, float) - centre
    da, db = np.linalg.norm(pa), np.linalg.norm(pb)
    theta = np.arccos(np.clip(pa @ pb / (da * db), -1, 1))
    arc = theta - np.arccos(r / da) - np.arccos(r / db)
    assert arc > 0, "the chord must touch the obstacle"
    return np.sqrt(da ** 2 - r ** 2) + np.sqrt(db ** 2 - r ** 2) + r * arc


def assert_length(got, expected, tol):
    err = abs(got - expected)
    print(f"length {got:.10f} mm, closed form {expected:.10f} mm, error {err:.2e} mm")
    assert err < tol


def long_cylinder(r, axis=(0.0, 1.0, 0.0), half=500.0):
    """A capsule long enough to be an infinite cylinder through the origin."""
    u = np.asarray(axis, float)
    return (-half * u, half * u, r)


def test_sphere_closed_form_length_and_tangents():
    r, c = 5.0, np.zeros(3)
    a, b = np.array([-20.0, 2.0, 1.0]), np.array([15.0, -3.0, 2.0])
    res = shortest_path(a, b, [(c, c, r)], max_levels=5)
    assert_length(res["length"], tangent_arc_tangent(a, b, c, r), LENGTH_TOL)
    # a tangent leaves a at the angle whose cosine is √(d² − r²)/d to a→centre,
    # in the plane of a, b and the centre
    for p, t in ((a, res["tangent_a"]), (b, res["tangent_b"])):
        d = np.linalg.norm(p)
        assert abs(t @ (-p / d) - np.sqrt(d ** 2 - r ** 2) / d) < 5e-5
        assert abs(t @ np.cross(a, b) / np.linalg.norm(np.cross(a, b))) < 5e-5
    assert outside_capsules(res["points"], [(c, c, r)]).min() > -1e-9


def test_cylinder_cross_section_and_axial_rise():
    r = 4.0
    cyl = long_cylinder(r)
    a, b = np.array([-18.0, 0.0, 1.0]), np.array([12.0, 0.0, 0.5])
    H = tangent_arc_tangent(a[[0, 2]], b[[0, 2]], np.zeros(2), r)
    res = shortest_path(a, b, [cyl], max_levels=5)
    assert_length(res["length"], H, LENGTH_TOL)
    # the same ends 7 mm apart along the axis: the helix unrolls to a line
    rise = b + np.array([0.0, 7.0, 0.0])
    res = shortest_path(a, rise, [cyl], max_levels=5)
    assert_length(res["length"], np.hypot(H, 7.0), LENGTH_TOL)


def test_chord_that_misses_is_straight():
    a, b = np.array([-10.0, 0.0, 6.0]), np.array([10.0, 0.0, 5.5])
    res = shortest_path(a, b, [long_cylinder(5.0)], max_levels=2, min_levels=2)
    assert_length(res["length"], np.linalg.norm(b - a), 1e-9)
    assert np.allclose(res["tangent_a"], (b - a) / np.linalg.norm(b - a), atol=1e-9)
    assert np.allclose(res["tangent_b"], (a - b) / np.linalg.norm(b - a), atol=1e-9)


def test_capsule_end_cap_and_cylinder():
    """One capsule along z from (0, 0, −40) to the origin, r = 6: over its end
    cap the path is the sphere's; across its middle, the cylinder's."""
    r = 6.0
    cap = (np.array([0.0, 0.0, -40.0]), np.zeros(3), r)
    a, b = np.array([-20.0, 0.0, 3.0]), np.array([16.0, 0.0, 2.0])
    res = shortest_path(a, b, [cap], max_levels=5)
    assert_length(res["length"], tangent_arc_tangent(a, b, np.zeros(3), r), LENGTH_TOL)
    a, b = np.array([-20.0, 1.0, -20.0]), np.array([16.0, 0.5, -20.0])
    res = shortest_path(a, b, [cap], max_levels=5)
    H = tangent_arc_tangent(a[:2], b[:2], np.zeros(2), r)
    assert_length(res["length"], H, LENGTH_TOL)


def test_two_cylinders_in_series():
    """Over the tops of two parallel cylinders (r = 5, centres 30 mm apart):
    tangent, arc, the common tangent (30 mm), arc, tangent."""
    r, D = 5.0, 30.0
    caps = [long_cylinder(r), (np.array([D, -500.0, 0.0]), np.array([D, 500.0, 0.0]), r)]
    a, b = np.array([-20.0, 0.0, 1.0]), np.array([D + 20.0, 0.0, 2.0])
    res = shortest_path(a, b, caps, n_points=31, max_levels=4)
    # a's upper tangent point on circle 1 at angle φa, b's on circle 2 at φb
    (ax, az), (bx, bz) = a[[0, 2]], (b - caps[1][0])[[0, 2]]
    da, db = np.hypot(ax, az), np.hypot(bx, bz)
    phi_a = np.arctan2(az, ax) - np.arccos(r / da)
    phi_b = np.arctan2(bz, bx) + np.arccos(r / db)
    L = (np.sqrt(da ** 2 - r ** 2) + r * (phi_a - np.pi / 2) + D
         + r * (np.pi / 2 - phi_b) + np.sqrt(db ** 2 - r ** 2))
    # four lift-off/touch-down points: the grid-phase error (~h³) decays more
    # slowly here; 6.7e-5 mm at 255 points, 1.7e-6 mm at 511
    assert_length(res["length"], L, 1e-4)


def hanging_string(P=50.0, r=5.0, L0=40.0):
    """Anchor A left of a bone (axis along y, radius r); the string runs over
    it and hangs down to a free node loaded by P."""
    b = ModelBuilder("hang")
    b.add_node("A", [-20.0, 0.0, 0.0], fixed=True)
    b.add_node("N", [r + 1.0, 0.0, 2.0])
    b.add_node("B0", [0.0, -10.0, 0.0], fixed=True)
    b.add_node("B1", [0.0, 10.0, 0.0], fixed=True)
    b.add_bone("bone", "B0", "B1", radius=r)
    b.add_string("s", "A", "N", modulus=1000.0, radius=0.5, rest_length=L0)
    b.add_load("N", [0.0, 0.0, -P])
    return b.finalize()


def test_hanging_load_over_a_bone():
    P, r, L0 = 50.0, 5.0, 40.0
    m = hanging_string(P, r, L0)
    res = solve_network(m, n_points=15, levels=4)   # 15 → 31 → 63 → 127 points
    assert res["converged"]
    ea = 1000.0 * np.pi * 0.25
    L = L0 * (1 + P / ea)
    # tangent from A (|A| = 20) over the top to the lift-off point (r, 0, 0)
    wrapped = np.sqrt(20.0 ** 2 - r ** 2) + r * (np.pi - np.arccos(r / 20.0))
    assert abs(res["tension"][0] - P) < 2e-4 * P
    assert np.allclose(res["positions"][1], [r, 0.0, -(L - wrapped)], atol=3e-3)
    # the supports (anchor, bone ends) carry the load
    total = res["reaction"].sum(axis=0) + m.loads[:m.n_user_nodes].sum(axis=0)
    assert np.abs(total).max() < 1e-6 * P
    # the bone's contact force is the string's turn T (t_out − t_in), pushed down
    t_in = np.array([np.sqrt(400 - r * r), 0.0, r]) / 20.0  # unit, A towards its tangent point
    expected = -P * (np.array([0.0, 0.0, -1.0]) - t_in)
    assert np.allclose(res["contact_force"][0], -expected, atol=2e-2)


def test_v_of_two_strings_against_the_reference():
    b = ModelBuilder("v")
    b.add_node("L", [-10.0, 0.0, 10.0], fixed=True)
    b.add_node("R", [12.0, 0.0, 9.0], fixed=True)
    b.add_node("J", [0.5, 0.0, 0.0])
    b.add_string("l", "L", "J", modulus=1000.0, radius=0.5, rest_length=13.0)
    b.add_string("r", "R", "J", modulus=800.0, radius=0.5, rest_length=14.0)
    b.add_load("J", [3.0, 0.0, -20.0])
    m = b.finalize()
    x_ref, ok, _ = solve_reference(m)
    assert ok
    res = solve_network(m, n_points=3, levels=1)
    assert res["converged"]
    assert np.allclose(res["positions"], x_ref[:m.n_user_nodes], atol=1e-7)
    total = res["reaction"].sum(axis=0) + m.loads[:m.n_user_nodes].sum(axis=0)
    assert np.abs(total).max() < 1e-7


@pytest.mark.skipif(os.environ.get("TI_TENDON_SLOW") != "1",
                    reason="a finger case takes ~10-30 s: set TI_TENDON_SLOW=1")
def test_finger_case_smoke():
    from ti_tendon import finger
    # the draped variant: its networks need no form-finding solve, so this
    # checks the oracle alone
    m = finger.with_loading(finger.networks("transverse_c1_i")[0], "extensor")
    res = solve_network(m, n_points=31, levels=2)
    assert res["converged"]
    total = res["reaction"].sum(axis=0) + m.loads[:m.n_user_nodes].sum(axis=0)
    assert np.abs(total).max() < 1e-5 * np.abs(m.loads).max()
    x = res["positions"]
    caps = [(x[i], x[j], r) for (i, j), r in zip(m.bone_nodes, m.bone_radius)]
    for k, e in enumerate(m.elements):
        if e.kind == STRING:   # every path point outside every bone
            assert outside_capsules(res["paths"][k], caps).min() > -1e-6
    assert np.all(res["tension"][[e.kind == STRING for e in m.elements]] >= 0)

"""The fine-polyline oracle (`ti_tendon.oracle.fine`): closed-form paths over
capsules, its error estimate, and one kernel network checked against it.

The closed forms run the ladder 128 → 256 → 512 pieces; each bound is 5–9×
the measured error (noted beside it) and far below what a wrong path (the
chord, a wrong side, an end tangent off the surface) would give."""
from __future__ import annotations

import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon import ModelBuilder
from ti_tendon.oracle.fine import NetworkCheck, fine_path

LEVELS = (128, 256, 512)
R = 8.0
CYLINDER = [(np.array([0.0, 0.0, -20.0]), np.array([0.0, 0.0, 20.0]), R)]


def _planar(A, B, r):
    """Tangent, arc, tangent round a circle of radius r about the origin (x–y
    plane), A to B clockwise seen from +z (over the top, +y)."""
    da, db = np.linalg.norm(A[:2]), np.linalg.norm(B[:2])
    turn = (np.arctan2(A[1], A[0]) - np.arctan2(B[1], B[0])) % (2 * np.pi)
    return (np.sqrt(da ** 2 - r ** 2) + np.sqrt(db ** 2 - r ** 2)
            + r * (turn - np.arccos(r / da) - np.arccos(r / db)))


def _over_the_top(A, B):
    return np.array([A, [0.0, 12.0, 0.0], B])


def test_planar_wrap_length_and_end_tangent():
    A, B = np.array([-30.0, 2.0, 0.0]), np.array([30.0, 2.0, 0.0])
    out = fine_path(A, B, CYLINDER, start=_over_the_top(A, B), levels=LEVELS)
    L = _planar(A, B, R)
    assert abs(out["L"] - L) < 4e-6                  # measured 7.3e-7 mm
    assert abs(out["L"] - L) <= out["L_err"]         # the estimate: 1.2e-5 mm
    # A leaves along its tangent to the circle
    phi = np.arctan2(A[1], A[0]) - np.arccos(R / np.linalg.norm(A[:2]))
    touch = R * np.array([np.cos(phi), np.sin(phi), 0.0])
    expected = (touch - A) / np.linalg.norm(touch - A)
    assert np.linalg.norm(out["ta"] - expected) < 3e-5   # measured 5.8e-6
    # Richardson gains over the finest level's polyline
    assert abs(out["L"] - L) < 0.1 * abs(out["levels"][-1]["L"] - L)


def test_helix_is_the_unrolled_line():
    A, B = np.array([-30.0, 2.0, -10.0]), np.array([30.0, 2.0, 10.0])
    out = fine_path(A, B, CYLINDER, start=_over_the_top(A, B), levels=LEVELS)
    L = np.hypot(_planar(A, B, R), 20.0)
    assert abs(out["L"] - L) < 4e-6                  # measured 6.9e-7 mm
    assert abs(out["L"] - L) <= out["L_err"]


def test_great_circle_over_the_end_sphere():
    cap = [(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, -30.0]), R)]
    A, B = np.array([-20.0, 0.0, 3.0]), np.array([20.0, 0.0, 3.0])
    out = fine_path(A, B, cap, start=np.array([A, [0.0, 0.0, 12.0], B]), levels=LEVELS)
    d = np.linalg.norm(A)
    arc = np.pi - 2 * np.arctan2(3.0, 20.0) - 2 * np.arccos(R / d)
    L = 2 * np.sqrt(d ** 2 - R ** 2) + R * arc
    assert abs(out["L"] - L) < 1e-6                  # measured 2.0e-7 mm
    assert abs(out["L"] - L) <= out["L_err"]


def test_path_from_the_surface_leaves_along_it():
    """A starts on the cylinder (a contact node): the path wraps from it, its
    tangent there is the circle's."""
    A = np.array([R * np.cos(2.5), R * np.sin(2.5), 0.0])
    B = np.array([30.0, 2.0, 0.0])
    out = fine_path(A, B, CYLINDER, start=_over_the_top(A, B), levels=LEVELS,
                    return_points=True)
    db = np.linalg.norm(B[:2])
    L = np.sqrt(db ** 2 - R ** 2) + R * (2.5 - np.arctan2(B[1], B[0]) - np.arccos(R / db))
    assert abs(out["L"] - L) < 5e-8                  # measured 5.6e-9 mm
    assert abs(out["L"] - L) <= out["L_err"]
    expected = np.array([np.sin(2.5), -np.cos(2.5), 0.0])
    assert np.linalg.norm(out["ta"] - expected) < 2e-6   # measured 2.7e-7
    # the first piece alone is a chord of the arc, off by O(h)
    P = out["points"]
    chord = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
    assert np.linalg.norm(chord - expected) > 1e-3


def test_chord_start_finds_the_same_side_of_a_clear_bone():
    """No wrap: with the bone out of the way the path is the chord."""
    A, B = np.array([-30.0, 20.0, 0.0]), np.array([30.0, 20.0, 0.0])
    out = fine_path(A, B, CYLINDER, levels=LEVELS)
    assert out["L"] == pytest.approx(60.0, abs=1e-12)
    assert out["levels"][-1]["active"] == 0


def test_levels_must_double():
    with pytest.raises(ValueError, match="double"):
        fine_path([0, 0, 0], [1, 0, 0], CYLINDER, levels=(128, 200))


def _hanging_network(P=50.0, r=5.0):
    """A string from an anchor over the top of a capsule bone down to a free
    node, which a second string pulls towards another anchor; the node
    loaded obliquely."""
    b = ModelBuilder("over one bone")
    b.add_node("A", [-20.0, 0.0, 0.0], fixed=True)
    b.add_node("C", [25.0, 0.0, -30.0], fixed=True)
    b.add_node("N", [r + 1.0, 0.0, 2.0])
    b.add_node("B0", [0.0, -10.0, 0.0], fixed=True)
    b.add_node("B1", [0.0, 10.0, 0.0], fixed=True)
    b.add_bone("bone", "B0", "B1", radius=r)
    b.add_string("over", "A", "N", modulus=1000.0, radius=0.5, rest_length=40.0, segments=8)
    b.add_string("side", "N", "C", modulus=1000.0, radius=0.5, rest_length=18.0)
    b.add_load("N", [0.0, 3.0, -P])
    return b.finalize()


def test_kernel_network_agrees_with_the_oracle():
    model = _hanging_network()
    r = tt.solve(model, max_iter=200_000)
    assert bool(r.converged[0])
    check = NetworkCheck(r, 0, levels=LEVELS)
    tmax = check.tmax
    k = model.element_index("over")
    assert r.length[0, k] > np.linalg.norm(r.positions[0, model.node_index("N")]
                                           - r.positions[0, model.node_index("A")]) + 1.0  # wraps
    rc = check.residual_check()
    assert rc["tmax"] == tmax > 10.0
    assert rc["dT"] <= 1e-5 and rc["residual"] <= 1e-5
    assert rc["T_err"] <= 1e-6
    os_ = check.outer_solve()
    assert os_["dT"] <= 1e-5 and os_["residual"] <= 1e-8
    assert os_["dx"] <= 1e-4 and os_["min_gap_free"] > 0


def test_vertices_resting_on_a_bone_without_force_do_not_cycle():
    """A finger path at the oracle's finest level (2,048 pieces, four capsules;
    tests/data, from "with the band, proximal, flexed, interosseous"): ~1,300
    of its vertices rest on bones with multipliers of round-off, ~1e-15, of
    either sign.  Released at any negative multiplier, they were caught again
    on the next pass and the active set cycled for 200 iterations — with
    Taichi started in the process, whose floating-point settings change
    NumPy's last bits (not without it).  Released only below −`PULL_TOL` ×
    the scale, it converges in a few iterations with every vertex outside
    every capsule to round-off."""
    from pathlib import Path

    from ti_tendon import runtime
    from ti_tendon.oracle import fine

    runtime.ensure()
    data = np.load(Path(__file__).parent / "data" / "oracle_resting_contacts.npz")
    start = fine._midpoints(data["coarse"])
    caps = [(c[:3], c[3:6], float(c[6])) for c in data["capsules"]]
    path, info = fine._solve_polyline(start, caps)
    assert info["iterations"] < 20
    assert info["kkt"] < 1e-12 and info["min_gap"] > -1e-12
    assert np.array_equal(path[[0, -1]], start[[0, -1]])

"""Contact with bones: a crease between two capsules, a junction on a bone, a wrap
over two bones in series, warm starts — against the SciPy contact oracle
(`ti_tendon.reference.solve_reference_contact`, SLSQP with one inequality per
contact node and capsule, polished on its KKT conditions) and against what the
output alone must satisfy (every contact node's force along its contact normals,
bones balanced by the lever rule).
"""
from __future__ import annotations

import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon import ModelBuilder
from ti_tendon.reference import solve_reference_contact

S60, C60 = np.sin(np.radians(60.0)), np.cos(np.radians(60.0))
BISECTOR = np.array([-0.5, -S60, 0.0])     # into the inside of the 60° "flexed joint"
ACROSS = np.array([S60, -0.5, 0.0])        # in the plane z = 0, across the bisector


def joint(b: ModelBuilder, r_a=10.0, r_b=10.0):
    """Two bones meeting at J (0, 0, 0) at 120° (a joint flexed by 60°), axes in z = 0:
    A from (−40, 0, 0), B to 40 (cos 60°, −sin 60°, 0); all three nodes fixed."""
    b.add_node("P0", [-40.0, 0.0, 0.0], fixed=True)
    b.add_node("J", [0.0, 0.0, 0.0], fixed=True)
    b.add_node("P2", [40.0 * C60, -40.0 * S60, 0.0], fixed=True)
    b.add_bone("A", "P0", "J", radius=r_a)
    b.add_bone("B", "J", "P2", radius=r_b)


def crease_point(r_a=10.0, r_b=10.0):
    """The inside crease of `joint` in the plane z = 0: at r_a below bone A
    (y = −r_a) and r_b from bone B's axis."""
    x = (0.5 * r_a - r_b) / S60
    return np.array([x, -r_a, 0.0])


def crease_model(side=5.0, load=20.0, r_b=10.0):
    """A junction held to the bones' plane z = 0 (the symmetry plane of the joint:
    out of it the crease point is a saddle) and pushed by ``load`` N from outside
    towards the joint through the crease (plus ``side`` N across that line) into
    the crease on the inside of the joint; a string to an anchor outside pulls it
    back with a few newtons."""
    c = crease_point(10.0, r_b)
    out = c / np.linalg.norm(c)
    across = np.cross([0.0, 0.0, 1.0], out)
    b = ModelBuilder("crease")
    joint(b, r_b=r_b)
    b.add_node("anchor", c + 48.45 * out, fixed=True)
    b.add_node("hub", c + 13.0 * out, plane={"point": [0, 0, 0], "normal": [0, 0, 1]})
    b.add_string("s", "anchor", "hub", modulus=1000.0, radius=0.5, rest_length=48.0)
    b.add_load("hub", -load * out + side * across)
    return b.finalize()


def bone_forces_from_oracle(model, ref):
    out = np.zeros((len(model.bone_names), 3))
    for (i, c), f in ref["contact"].items():
        out[c] -= f
    return out


def check_against_contact_oracle(model, r, atol_x=1e-2, atol_f=1e-2):
    """Positions within ``atol_x`` mm, reactions and bone contact forces within
    ``atol_f`` N of the oracle's; the oracle itself converged."""
    ref = solve_reference_contact(model)
    assert ref["converged"], ref["residual"]
    assert bool(r.converged[0]), r.to_dict().get("diagnostics")
    np.testing.assert_allclose(r.positions[0], ref["positions"], rtol=0, atol=atol_x)
    np.testing.assert_allclose(r.reaction[0], ref["reaction"], rtol=0, atol=atol_f)
    np.testing.assert_allclose(r.bone_contact_force[0], bone_forces_from_oracle(model, ref),
                               rtol=0, atol=atol_f)
    return ref


def check_contact_from_output(model, r, b=0):
    """From the JSON alone: every free node's force (loads + strings along their
    paths) is balanced by pushes along its contact normals (outward from the bones'
    axes) and the plane's normal, with non-negative contact forces."""
    d = r.to_dict(b)
    pos = r.positions[b]
    force = r.loads[b].copy()
    for name, s in d["strings"].items():
        k = model.element_index(name)
        path = np.asarray(s["path"])
        seg_t = r.tension_internal[b][model.owner == k]
        for j, t in enumerate(seg_t):
            u = path[j + 1] - path[j]
            u /= np.linalg.norm(u)
            force[model.paths[k][j]] += t * u
            force[model.paths[k][j + 1]] -= t * u
    worst = 0.0
    for i in np.nonzero(~model.fixed)[0]:
        normals = []
        for c, (ia, ib) in enumerate(model.bone_nodes):
            a, bb = pos[ia], pos[ib]
            t = np.clip((pos[i] - a) @ (bb - a) / ((bb - a) @ (bb - a)), 0, 1)
            q = a + t * (bb - a)
            dist = np.linalg.norm(pos[i] - q)
            assert dist >= model.bone_radius[c] * (1 - 1e-9), "inside a bone"
            if model.contact[i] and dist <= model.bone_radius[c] * (1 + 1e-6):
                normals.append((pos[i] - q) / dist)
        pn = model.plane_normal[i]
        cols = normals + ([pn, -pn] if np.any(pn) else [])
        if cols:
            from scipy.optimize import nnls
            lam, res = nnls(np.array(cols).T, -force[i])
        else:
            res = np.linalg.norm(force[i])
        worst = max(worst, res)
    return worst


# --- the crease ---------------------------------------------------------------------------
@pytest.mark.parametrize("side, r_b", [(5.0, 10.0), (-3.0, 10.0), (3.0, 8.0)])
def test_junction_in_the_crease_matches_the_oracle(side, r_b):
    """Pressed into the crease of two capsules, the junction touches both: it
    converges (before issue 10 it never did: 200,000 sweeps, 10.9 N unbalanced on
    the first case) to the oracle's point and contact forces, each bone's contact
    force handed to its own end nodes by the lever rule."""
    model = crease_model(side=side, r_b=r_b)
    r = tt.solve(model, method="relax", max_iter=20_000)
    check_against_contact_oracle(model, r)
    hub = model.node_index("hub")
    assert {int(r.contact_bone[0, hub]), int(r.contact_bone_second[0, hub])} == {0, 1}
    # both bones push: the crease point itself
    C = r.bone_contact_force[0]
    assert np.linalg.norm(C[0]) > 0.1 and np.linalg.norm(C[1]) > 0.1
    x = r.positions[0, hub]
    for c, rad in enumerate((10.0, r_b)):
        a, b = model.positions[model.bone_nodes[c]]
        t = np.clip((x - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        assert np.linalg.norm(x - (a + t * (b - a))) == pytest.approx(rad, abs=1e-9)
    assert check_contact_from_output(model, r) <= r.tolerance[0] * 1.001


def test_junction_pushed_past_the_crease_rolls_onto_one_bone():
    """Pushed hard enough across the bisector, the junction leaves the crease and
    rests on bone A alone, as the oracle finds too (the active set lets go)."""
    model = crease_model(side=-8.0)
    r = tt.solve(model, method="relax", max_iter=20_000)
    ref = check_against_contact_oracle(model, r)
    hub = model.node_index("hub")
    assert set(ref["contact"]) == {(hub, 0)}
    assert int(r.contact_bone[0, hub]) == 0 and int(r.contact_bone_second[0, hub]) == -1


def test_crease_warm_start_keeps_contact():
    """A warm start from the converged crease keeps both contacts: it is at
    equilibrium already (0 sweeps) with the same contact set and forces."""
    model = crease_model()
    r = tt.solve(model, method="relax", max_iter=20_000)
    w = tt.solve(model, method="relax", state=r, max_iter=20_000)
    assert bool(w.converged[0]) and int(w.iterations[0]) == 0
    hub = model.node_index("hub")
    assert {int(w.state.contact_bone[0, hub]), int(w.state.contact_bone_second[0, hub])} == {0, 1}
    np.testing.assert_allclose(w.bone_contact_force, r.bone_contact_force, atol=1e-9)
    np.testing.assert_allclose(w.positions, r.positions, atol=1e-12)


# --- exact strings (string_model="exact", issue 19) -------------------------------------
EA = 1000.0 * np.pi * 0.25          # N: E = 1000 MPa, r = 0.5 mm


def solve_path(model, max_iter=50_000):
    """The relaxation with exact strings: one element per string, its path the
    shortest over the bones (kernels/paths.py); segments only sample it."""
    from ti_tendon import runtime
    from ti_tendon.solver import make_params, make_state
    from ti_tendon.solvers import Relaxation, SolverOptions
    runtime.ensure("cpu", "f64")
    params, start = make_params(model)
    state = make_state(model, params, start)
    r = Relaxation(SolverOptions(max_iter=max_iter), string_model="exact").solve(model, params,
                                                                                 state)
    assert bool(r.converged[0]), r.to_dict().get("diagnostics")
    return r


def wrap_model(segments, load=50.0, rest=80.0, anchor=(-40.0, 4.0), name="wrap"):
    """A string from a fixed anchor over a fixed capsule (r = 8 mm, axis z through
    the origin) to a free end pulled down by ``load`` N; it starts straight
    through the bone at y = 4."""
    b = ModelBuilder(name)
    b.add_node("anchor", [anchor[0], anchor[1], 0.0], fixed=True)
    b.add_node("end", [40.0, 4.0, 0.0])
    b.add_node("bone_a", [0.0, 0.0, -20.0], fixed=True)
    b.add_node("bone_b", [0.0, 0.0, 20.0], fixed=True)
    b.add_bone("cylinder", "bone_a", "bone_b", radius=8.0)
    b.add_string("tendon", "anchor", "end", modulus=1000.0, radius=0.5, rest_length=rest,
                 segments=segments)
    b.add_load("end", [0.0, -load, 0.0])
    return b.finalize()


def wrap_closed_form(load=50.0, rest=80.0, anchor=(-40.0, 4.0), r=8.0):
    """The free end's position: tangent from the anchor, arc over the top, straight
    drop at x = r; the path length is L0 (1 + F/EA): `lift_off_closed_form`
    with the pull straight down."""
    return lift_off_closed_form(0.0, load, rest, anchor, r)[0]


@pytest.mark.parametrize("segments, end_tol", [(8, 1.0), (24, 0.25), (80, 0.25)])
def test_frictionless_wrap_carries_one_tension(segments, end_tol):
    """Tension equal along the wrap (one number), the anchor's reaction equal to
    the load, the free end at the closed form (targets of issue 10: 1 mm at 8
    segments, 0.25 mm at 24; measured ~1e-4 mm: the wrapped path is exact)."""
    model = wrap_model(segments)
    r = solve_path(model)
    k = model.element_index("tendon")
    seg_t = r.tension_internal[0][model.owner == k]
    assert (seg_t.max() - seg_t.min()) <= 1e-6 * seg_t.max()
    assert r.tension[0, k] == pytest.approx(50.0, rel=1e-6)
    d = r.to_dict()["strings"]["tendon"]
    assert d["tension_min"] == pytest.approx(d["tension_max"], rel=1e-12)
    R = r.reaction[0, model.node_index("anchor")]
    assert np.linalg.norm(R) == pytest.approx(50.0, rel=1e-6)
    end = r.positions[0, model.node_index("end")]
    assert np.linalg.norm(end - wrap_closed_form()) <= min(end_tol, 1e-3)
    assert r.length[0, k] == pytest.approx(80.0 * (1 + 50.0 / EA), rel=1e-6)
    # the bone takes the rest, frictionless (no axial part), through its end nodes
    C = r.bone_contact_force[0, 0]
    np.testing.assert_allclose(C, R + r.loads[0].sum(axis=0), atol=1e-6 * 50 * segments)
    assert abs(C[2]) <= 1e-9
    ends = [model.node_index("bone_a"), model.node_index("bone_b")]
    np.testing.assert_allclose(r.reaction[0, ends].sum(axis=0), -C, atol=1e-6 * 50 * segments)
    # the reported path leaves every node along its own line (tangent points added)
    path = np.asarray(d["path"])
    assert len(path) > segments + 1
    radial = np.hypot(path[:, 0], path[:, 1])
    assert radial.min() >= 8.0 * (1 - 1e-9)


def test_wrap_over_two_bones_in_series():
    """Over two parallel cylinders (r = 8 and 5, axes z through (0, 0) and (30, −12)):
    one tension, and the end where the closed form (tangent, arc, common
    tangent, arc, drop) puts it."""
    b = ModelBuilder("two bones")
    b.add_node("anchor", [-40.0, 4.0, 0.0], fixed=True)
    b.add_node("end", [60.0, 0.0, 0.0])
    for name, (cx, cy, rad) in {"one": (0.0, 0.0, 8.0), "two": (30.0, -12.0, 5.0)}.items():
        b.add_node(f"{name}_a", [cx, cy, -20.0], fixed=True)
        b.add_node(f"{name}_b", [cx, cy, 20.0], fixed=True)
        b.add_bone(name, f"{name}_a", f"{name}_b", radius=rad)
    b.add_string("tendon", "anchor", "end", modulus=1000.0, radius=0.5, rest_length=100.0,
                 segments=24)
    b.add_load("end", [0.0, -50.0, 0.0])
    model = b.finalize()
    r = solve_path(model)
    k = model.element_index("tendon")
    seg_t = r.tension_internal[0][model.owner == k]
    assert (seg_t.max() - seg_t.min()) <= 1e-6 * seg_t.max()
    assert r.tension[0, k] == pytest.approx(50.0, rel=1e-6)
    # closed form: over the top of 'one', down round the outside of 'two', drop at x = 35
    A, c1, r1, c2, r2 = np.array([-40.0, 4.0]), np.zeros(2), 8.0, np.array([30.0, -12.0]), 5.0
    dA = np.linalg.norm(A - c1)
    phi_a = np.arctan2(A[1], A[0]) - np.arccos(r1 / dA)      # tangent point from the anchor
    dc = c2 - c1                                              # outer common tangent (same side)
    ang = np.arctan2(dc[1], dc[0]) + np.arccos((r1 - r2) / np.linalg.norm(dc))
    gap = np.sqrt(dc @ dc - (r1 - r2) ** 2)
    path = (np.sqrt(dA ** 2 - r1 ** 2) + r1 * (phi_a - ang) + gap + r2 * (ang - 0.0))
    drop = 100.0 * (1 + 50.0 / EA) - path
    end = r.positions[0, model.node_index("end")]
    np.testing.assert_allclose(end, [35.0, -12.0 - drop, 0.0], atol=1e-3)
    C = r.bone_contact_force[0]
    assert np.linalg.norm(C[0]) > 10 and np.linalg.norm(C[1]) > 10


def test_branching_junction_on_a_bone_matches_the_oracle(monkeypatch):
    """A junction of three strings resting on a bone (free in 3-D, pressed onto it
    by a load): positions, reactions and the bone's contact force against the
    oracle — with the chain's straight strings (``segments = 1``), which run
    through the bone as the oracle's do; exact strings wrap it and the junction
    settles on its side, 6 mm away (another problem)."""
    monkeypatch.setenv("TI_TENDON_STRINGS", "chain")
    b = ModelBuilder("junction on a bone")
    b.add_node("a", [0.0, 0.0, -30.0], fixed=True)
    b.add_node("z", [0.0, 0.0, 30.0], fixed=True)
    b.add_bone("bone", "a", "z", radius=6.0)
    b.add_node("J", [0.0, 10.0, 0.0])
    for name, p in {"A1": [-30.0, 20.0, -10.0], "A2": [30.0, 18.0, 5.0],
                    "A3": [2.0, 25.0, 35.0]}.items():
        b.add_node(name, p, fixed=True)
        b.add_string(f"s{name}", name, "J", modulus=1000.0, radius=0.5,
                     rest_length=0.95 * float(np.linalg.norm(np.asarray(p) - [0.0, 10.0, 0.0])))
    b.add_load("J", [3.0, -400.0, 2.0])
    model = b.finalize()
    r = tt.solve(model, method="relax", max_iter=20_000)
    ref = check_against_contact_oracle(model, r, atol_x=1e-3, atol_f=1e-3)
    J = model.node_index("J")
    assert (J, 0) in ref["contact"] and int(r.contact_bone[0, J]) == 0
    assert check_contact_from_output(model, r) <= r.tolerance[0] * 1.001


@pytest.mark.parametrize("flex", [20.0, 80.0])
def test_path_string_over_a_flexed_joint(flex):
    """Over a joint (capsules r = 8 and 6 meeting at ``flex`` degrees) from a fixed
    anchor to an end pulled along the distal bone: one tension equal to the
    load (to 1e-6), where the chain of springs, started through the bones,
    ends with segments at 20–5,700 N."""
    a = np.radians(flex)
    b = ModelBuilder("over a joint")
    b.add_node("P0", [-40.0, 0.0, 0.0], fixed=True)
    b.add_node("J", [0.0, 0.0, 0.0], fixed=True)
    b.add_node("P2", [40.0 * np.cos(a), -40.0 * np.sin(a), 0.0], fixed=True)
    b.add_bone("A", "P0", "J", radius=8.0)
    b.add_bone("B", "J", "P2", radius=6.0)
    b.add_node("anchor", [-35.0, 9.0, 0.0], fixed=True)
    end = 35.0 * np.array([np.cos(a), -np.sin(a), 0.0]) + 7.0 * np.array([np.sin(a), np.cos(a), 0.0])
    b.add_node("end", end)
    b.add_string("t", "anchor", "end", modulus=1000.0, radius=0.5, segments=16,
                 rest_length=0.97 * float(np.linalg.norm(end - [-35.0, 9.0, 0.0])))
    b.add_load("end", 30.0 * np.array([np.cos(a), -np.sin(a), 0.0]))
    model = b.finalize()
    r = solve_path(model)
    seg_t = r.tension_internal[0][model.owner == model.element_index("t")]
    assert seg_t.max() - seg_t.min() <= 1e-6 * 30.0
    assert r.tension[0, model.element_index("t")] == pytest.approx(30.0, rel=1e-6)
    assert np.linalg.norm(r.reaction[0, model.node_index("anchor")]) == pytest.approx(30.0, rel=1e-6)
    # the bones are pressed, and everything balances
    assert np.linalg.norm(r.bone_contact_force[0]) > 1.0
    np.testing.assert_allclose(r.reaction[0].sum(axis=0) + r.loads[0].sum(axis=0), 0.0,
                               atol=20 * r.tolerance[0])


def test_path_string_round_a_capsule_is_independent_of_its_segments():
    """Round a capsule's side, out of any symmetry plane (r = 6, anchor above it,
    load sideways and down): the wrapped path is exact, so the free end lands on
    the same point with 8, 16 and 24 segments, and the tension is the load's."""
    ends = []
    load = np.array([10.0, 15.0, -50.0])
    for segments in (8, 16, 24):
        b = ModelBuilder("round a capsule")
        b.add_node("anchor", [-15.0, 3.0, 6.5], fixed=True)
        b.add_node("end", [8.0, 0.0, -25.0])
        b.add_node("a", [-40.0, 0.0, 0.0], fixed=True)
        b.add_node("b", [0.0, 0.0, 0.0], fixed=True)
        b.add_bone("bone", "a", "b", radius=6.0)
        b.add_string("t", "anchor", "end", modulus=1000.0, radius=0.5, rest_length=60.0,
                     segments=segments)
        b.add_load("end", load)
        model = b.finalize()
        r = solve_path(model)
        assert r.tension[0, 0] == pytest.approx(np.linalg.norm(load), rel=1e-6)
        assert np.linalg.norm(r.bone_contact_force[0]) > 1.0
        ends.append(r.positions[0, model.node_index("end")])
    assert np.abs(np.array(ends) - ends[-1]).max() <= 1e-3


def test_exact_string_against_its_numpy_twin_and_the_oracle():
    """The kernel's exact string (8 segments) over the capsule: its path length
    equals the NumPy twin's (`paths.string_piece` held to the kernel's side
    of the bone: the wrap passes half a turn, so the shorter way round is the
    other side) at the same end points, and the independent polyline oracle
    (`ti_tendon.oracle`) puts the free end and the tension where the kernel
    does."""
    from ti_tendon import oracle, paths
    model = wrap_model(8)
    r = solve_path(model)
    x = r.positions[0]
    caps = [(x[i], x[j], rad) for (i, j), rad in zip(model.bone_nodes, model.bone_radius)]
    a, z = model.node_index("anchor"), model.node_index("end")
    assert int(r.state.bridge_count[0, 0]) == 0
    stick = tuple(int(v) for v in r.state.path_stick[0, 0, 0])
    assert paths.string_piece(x[a], x[z], caps, stick=stick)[0] == pytest.approx(
        r.length[0, 0], rel=1e-9)
    assert paths.string_piece(x[a], x[z], caps)[0] < r.length[0, 0] - 1.0
    ref = oracle.solve_network(model)
    assert ref["tension"][0] == pytest.approx(r.tension[0, 0], rel=2e-3)
    np.testing.assert_allclose(ref["positions"][z], x[z], atol=2e-2)


def test_reference_solver_takes_per_network_radii():
    """`solve_reference_contact(..., bone_radius=)` (one network of a batch whose
    radii differ from its model's) is the model drawn with those radii."""
    import dataclasses
    m12 = crease_model(r_b=12.0)
    m10 = dataclasses.replace(m12, bone_radius=np.array([10.0, 10.0]))
    drawn = solve_reference_contact(m12)
    given = solve_reference_contact(m10, bone_radius=m12.bone_radius)
    own = solve_reference_contact(m10)
    assert drawn["converged"] and given["converged"] and own["converged"]
    np.testing.assert_allclose(given["positions"], drawn["positions"], rtol=0, atol=1e-9)
    hub = m12.node_index("hub")
    assert np.linalg.norm(given["positions"][hub] - own["positions"][hub]) > 0.1


def lift_off_closed_form(alpha, load=50.0, rest=80.0, anchor=(-40.0, 4.0), r=8.0):
    """The free end of `wrap_model`'s string pulled by ``load`` N along
    (sin α, −cos α): over the top of the bone to the point r (cos α, sin α),
    where the circle's clockwise tangent is the load's direction, then straight
    — or, once α passes the anchor's upper tangent angle (the arc has shrunk to
    nothing), straight from the anchor.  Path length L0 (1 + F/EA)."""
    A = np.asarray(anchor)
    f = np.array([np.sin(alpha), -np.cos(alpha)])
    length = rest * (1.0 + load / EA)
    dA = np.linalg.norm(A)
    phi_t = np.arctan2(A[1], A[0]) - np.arccos(r / dA)
    if alpha >= phi_t:                                    # lifted off
        return np.append(A + length * f, 0.0), False
    leave = r * np.array([np.cos(alpha), np.sin(alpha)])
    straight = length - np.sqrt(dA ** 2 - r ** 2) - r * (phi_t - alpha)
    return np.append(leave + straight * f, 0.0), True


def test_a_string_lifts_off_and_touches_down_as_its_end_moves():
    """Issue 19: the wrap's pull turned past the anchor's tangent (~95.8°): the
    arc shrinks to nothing and the string leaves the bone, each equilibrium at
    its closed form — warm-started from the previous one both ways (lift-off,
    then touch-down), and with one tension and no push on the bone once off."""
    from ti_tendon import runtime
    from ti_tendon.solver import make_params, make_state
    from ti_tendon.solvers import Relaxation, SolverOptions

    runtime.ensure("cpu", "f64")
    exact = Relaxation(SolverOptions(max_iter=50_000), string_model="exact")
    model = wrap_model(8)
    angles = np.radians([80.0, 90.0, 94.0, 97.0, 105.0, 120.0])
    end = model.node_index("end")
    k = model.element_index("tendon")
    loads = np.zeros((len(angles), model.n_user_nodes, 3))
    loads[:, end, 0] = 50.0 * np.sin(angles)
    loads[:, end, 1] = -50.0 * np.cos(angles)
    for order in (range(len(angles)), reversed(range(len(angles)))):
        prev = None
        for i in order:
            params, start = make_params(model, loads=loads[i:i + 1])
            r = exact.solve(model, params,
                            prev.state if prev else make_state(model, params, start))
            assert bool(r.converged[0])
            want, wrapped = lift_off_closed_form(angles[i])
            assert np.linalg.norm(r.positions[0, end] - want) <= 1e-3
            assert r.tension[0, k] == pytest.approx(50.0, rel=1e-6)
            push = np.linalg.norm(r.bone_contact_force[0, 0])
            assert (push > 1.0) if wrapped else (push <= 1e-9)
            prev = r


@pytest.mark.parametrize("pull", [0.01, 0.002])
def test_a_junction_pulled_off_a_bone_hovers_at_the_closed_form(pull):
    """A node on top of a cylinder (r = 8 mm) with two strings leaving it along
    the bone, round each side to an anchor (T ≈ 50 N), pulled off by a small
    ``pull``: each string leaves it at an angle θ below the horizontal with
    cos(90° − θ) = sqrt(1 − (r/ρ)²), so it hovers at ρ − r = r/2 (F / 2T)²
    (4e-8 and 1.6e-9 mm) with no contact force — which a contact tolerance of
    1e-9 × r (8e-9 mm) snapped onto the surface, where the pull stayed
    unbalanced and the relaxation never converged."""
    from ti_tendon import wrapping
    r, tension = 8.0, 50.0
    top = np.array([0.0, r, 0.0])
    b = ModelBuilder("hover")
    b.add_node("bone_a", [0.0, 0.0, -20.0], fixed=True)
    b.add_node("bone_b", [0.0, 0.0, 20.0], fixed=True)
    b.add_bone("cylinder", "bone_a", "bone_b", radius=r)
    b.add_node("J", top + [0.0, 0.5, 0.0])
    for name, x in (("A", -30.0), ("B", 30.0)):
        anchor = np.array([x, -10.0, 0.0])
        b.add_node(name, anchor, fixed=True)
        length = wrapping.wrapped_segment(top, anchor, [0, 0, -20.0], [0, 0, 20.0], r)[0]
        b.add_string(name.lower(), "J", name, modulus=1000.0, radius=0.5,
                     rest_length=length / (1 + tension / EA), segments=8)
    b.add_load("J", [0.0, pull, 0.0])
    model = b.finalize()
    res = solve_path(model, max_iter=20_000)
    x = res.positions[0, model.node_index("J")]
    rho = np.hypot(x[0], x[1])
    t = res.tension[0, model.element_index("a")]
    assert res.tension[0, model.element_index("b")] == pytest.approx(t, rel=1e-9)
    assert rho - r == pytest.approx(r / 2 * (pull / (2 * t)) ** 2, rel=1e-3)
    assert 2 * t * np.sqrt(1 - (r / rho) ** 2) == pytest.approx(pull, rel=1e-3)
    assert np.all(res.contact_force[0, model.node_index("J")] == 0.0)


@pytest.mark.parametrize("fixture", ["sampled_extensor_cycle", "sampled_lateral_band_cycle",
                                     "sampled_lateral_band_stall", "sampled_diagonal_stall",
                                     "sampled_transverse_crease_1", "sampled_transverse_crease_2"])
def test_a_sampled_fingers_string_finds_its_path(fixture):
    """States in which a sampled finger's string cycled or stalled for ever (tests/data/,
    every node held, so the path is the only unknown; see each file's
    "about"): from its cold start and from the cycling bridge points the
    kernel's path is shortest — the residual T |∇L| within 1e-6 of the
    tension — and as long as the independent polyline oracle's (to its own
    error estimate), where before the fixes each ended every sweep
    restructured (residual = T: 99.4 and 23.9 N) or stalled.  The extensor:
    a bridge point re-centred between a chord's far end and the next tangent
    point (mid-bone); the lateral band's cycle: a line-search trial taken
    though its piece cut a bone (with valid trials only, its cold start
    stalled at |∇L| ≈ 0.3); its stall: a bridge point on the bone its first
    piece wraps, its second piece's straight part leaving it into that bone
    (now re-seated where the part leaves it); the diagonal: a bridge point
    between a wrap shrunk to 0.006 mm and a wrap round another bone (now it
    lifts off)."""
    import dataclasses
    import json
    from pathlib import Path
    from ti_tendon import oracle, paths, runtime
    from ti_tendon.solver import make_params, make_state
    from ti_tendon.solvers import Relaxation, SolverOptions

    fix = json.loads((Path(__file__).parent / "data" / f"{fixture}.json").read_text())
    name, start, end = fix["string"]
    b = ModelBuilder(fixture)
    for node, x in fix["nodes"].items():
        b.add_node(node, x, fixed=True)
    for i, (a, z, radius) in enumerate(fix["bones"]):
        b.add_bone(f"bone{i}", a, z, radius=radius)
    b.add_string(name, start, end, modulus=1000.0, radius=0.5, rest_length=fix["rest_length"],
                 segments=16)
    model = b.finalize()
    k = model.element_index(name)
    runtime.ensure("cpu", "f64")
    params, first = make_params(model)
    cold = make_state(model, params, first)
    n = len(fix["bridges"])
    bridge_points = np.zeros((1, model.n_elements, paths.MAX_BRIDGES, 3))
    bridge_points[0, k, :n] = fix["bridges"]
    bridge_count = np.zeros((1, model.n_elements), np.int32)
    bridge_count[0, k] = n
    sticks = np.full((1, model.n_elements, paths.MAX_BRIDGES + 1, 3), -1, np.int32)
    sticks[..., 1] = 0
    held = np.asarray(fix["sticks"], np.int32).reshape(n + 1, -1)   # (bone, side[, crease])
    sticks[0, k, :n + 1, :held.shape[1]] = held
    warm = dataclasses.replace(cold, bridge_count=bridge_count, bridge_points=bridge_points,
                               path_stick=sticks)
    nodes = {node: np.array(x) for node, x in fix["nodes"].items()}
    caps = [(nodes[a], nodes[z], radius) for a, z, radius in fix["bones"]]
    ref = oracle.shortest_path(nodes[start], nodes[end], caps, n_points=31, max_levels=4)
    for state in (cold, warm):
        r = Relaxation(SolverOptions(max_iter=2000, abs_tol=1e-6 * 100.0),
                       string_model="exact").solve(model, params, state)
        assert bool(r.converged[0])
        assert abs(r.length[0, k] - ref["length"]) <= 3 * ref["error"] + 1e-6
        # the string's pull on its ends and its pressure on the bones balance (at
        # a point held on a crease too: without its pressure there, 0.017 N of
        # the 7.9 N band's on the second crease fixture)
        t = r.tension[0, k]
        assert np.abs(r.node_force[0].sum(axis=0)).max() <= 1e-6 * t
        ends = r.node_force[0][[model.node_index(start), model.node_index(end)]].sum(axis=0)
        assert np.abs(ends + r.bone_press[0].sum(axis=0)).max() <= 1e-6 * t

"""Obstacle kinds (issue 19): capsule, sphere, cylinder — each kind's NumPy
geometry against its ti.func twin, strings over a sphere and a cylinder against
their closed forms (straight, great circle / helix, straight) and the
independent polyline oracle, with both string models, and the kinds in the
builder and the model file."""
import subprocess
import sys

import numpy as np
import pytest
import taichi as ti

from ti_tendon import ModelBuilder, ModelError, oracle, physics, runtime, wrapping
from ti_tendon.kernels import contact as tc
from ti_tendon.kernels import physics as tp
from ti_tendon.model_file import load_model, model_from_dict, model_to_toml
from ti_tendon.physics import CAPSULE, CYLINDER, SPHERE
from ti_tendon.solver import solve

runtime.ensure("cpu", "f64")


@ti.kernel
def _kind_wraps(p: ti.types.ndarray(), q: ti.types.ndarray(), a: ti.types.ndarray(),
                b: ti.types.ndarray(), r: ti.types.ndarray(), kind: ti.types.ndarray(),
                out: ti.types.ndarray()):
    """Row i: the dispatch as the kernels use it (`bone_axis`, the one capsule
    wrap, the lever mapped back), then `bone_parameter` and `bone_gap` of p."""
    for i in range(p.shape[0]):
        pi = ti.Vector([p[i, 0], p[i, 1], p[i, 2]])
        qi = ti.Vector([q[i, 0], q[i, 1], q[i, 2]])
        ai = ti.Vector([a[i, 0], a[i, 1], a[i, 2]])
        bi = ti.Vector([b[i, 0], b[i, 1], b[i, 2]])
        a2, b2, t0, t1 = tp.bone_axis(kind[i], pi, qi, ai, bi, r[i])
        length, dp, dq, lever, w, sp, sq, phi, rim = tp.wrapped_segment_side(
            pi, qi, a2, b2, r[i], 0.0, 0.0, 0)
        out[i, 0] = length
        for c in ti.static(range(3)):
            out[i, 1 + c] = dp[c]
            out[i, 4 + c] = dq[c]
        out[i, 7] = t0 + lever * (t1 - t0)
        out[i, 8] = 1.0 if w else 0.0
        out[i, 9] = tp.bone_parameter(pi, ai, bi, kind[i])
        t, n, dist = tc.bone_gap(pi, ai, bi, r[i], kind[i])
        out[i, 10] = dist
        for c in ti.static(range(3)):
            out[i, 11 + c] = n[c]


def _random_obstacles(kind, n, rng):
    a = rng.normal(size=(n, 3)) * 10
    b = a.copy() if kind == SPHERE else a + rng.normal(size=(n, 3)) * 30
    r = rng.uniform(2, 8, n)
    mid = a + rng.uniform(-0.5, 1.5, (n, 1)) * (b - a)
    p = mid + rng.normal(size=(n, 3)) * 9
    q = mid + rng.normal(size=(n, 3)) * 9
    for x in (p, q):   # the ends outside the obstacle (on its surface at worst)
        s, nrm, dist = physics.bone_surface_point(x, a, b, r, kind)
        inside = dist < r * 1.05
        x[inside] = s[inside] + nrm[inside] * (0.05 * r[inside, None] + 1.0)
    return p, q, a, b, r


@pytest.mark.parametrize("kind", [CAPSULE, SPHERE, CYLINDER])
def test_each_kind_ti_func_twin_matches_numpy(kind):
    """The kernels' dispatch (bone_axis → the one wrap → the lever) against the
    NumPy one (`wrapping.bone_wrap`) on random segments round random obstacles
    of each kind, and the axis parameter and contact distance likewise; the
    NumPy wrap is never shorter than the chord, wraps exactly where the chord
    enters the obstacle, and ends its contact on the surface."""
    rng = np.random.default_rng(11 + kind)
    n = 150
    p, q, a, b, r = _random_obstacles(kind, n, rng)
    out = np.zeros((n, 14))
    _kind_wraps(p, q, a, b, r, np.full(n, kind, np.int32), out)
    n_wrapped = 0
    for i in range(n):
        L, dp, dq, lev, tan_p, tan_q, w = wrapping.bone_wrap(p[i], q[i], a[i], b[i], r[i], 0, kind)
        assert out[i, 8] == float(w)
        assert out[i, 0] == pytest.approx(L, rel=1e-11)
        np.testing.assert_allclose(out[i, 1:7], [*dp, *dq], rtol=1e-9, atol=1e-8)
        assert out[i, 7] == pytest.approx(lev, rel=1e-9, abs=1e-8)
        chord = np.linalg.norm(q[i] - p[i])
        assert L >= chord * (1 - 1e-12)
        s, t, gap = wrapping.bone_cut(p[i], q[i], a[i], b[i], r[i], kind)
        assert w == (gap < 0.0) or abs(gap) < 1e-6 * r[i]
        if w:
            n_wrapped += 1
            for x in (tan_p, tan_q):   # the contact ends on the obstacle's surface
                assert physics.bone_surface_point(x, a[i], b[i], r[i], kind)[2] == \
                    pytest.approx(r[i], rel=1e-9)
        t_np = physics.bone_parameter(p[i], a[i], b[i], kind)
        assert out[i, 9] == pytest.approx(float(t_np), rel=1e-12, abs=1e-12)
        assert out[i, 10] == pytest.approx(
            float(physics.bone_surface_point(p[i], a[i], b[i], r[i], kind)[2]), rel=1e-12)
    assert 15 <= n_wrapped <= n - 15     # both wrapped and straight cases were tested
    if kind == SPHERE:
        assert np.all(out[:, 9] == 0.0)   # a point axis: t = 0, no 0/0
    if kind == CYLINDER:   # the infinite axis: parameters beyond the nodes occur
        assert np.any(out[:, 9] < 0.0) and np.any(out[:, 9] > 1.0)


def _sphere_closed_form(A, B, c, r):
    """Tangent, great-circle arc, tangent: the length over a sphere."""
    da, db = np.linalg.norm(A - c), np.linalg.norm(B - c)
    gamma = np.arccos(np.dot(A - c, B - c) / (da * db))
    theta = gamma - np.arccos(r / da) - np.arccos(r / db)
    assert 0 < theta < np.pi
    return np.sqrt(da ** 2 - r ** 2) + np.sqrt(db ** 2 - r ** 2) + r * theta


def _cylinder_closed_form(A, B, a, u, r):
    """Tangent, helix, tangent over the infinite cylinder: the unrolled line
    √(H² + Δz²), H = √(ρA² − r²) + r θ + √(ρB² − r²)."""
    za, zb = (A - a) @ u, (B - a) @ u
    pa, pb = A - a - za * u, B - a - zb * u
    ra, rb = np.linalg.norm(pa), np.linalg.norm(pb)
    theta = np.arccos(pa @ pb / (ra * rb)) - np.arccos(r / ra) - np.arccos(r / rb)
    assert 0 < theta < np.pi
    H = np.sqrt(ra ** 2 - r ** 2) + r * theta + np.sqrt(rb ** 2 - r ** 2)
    return np.hypot(H, zb - za)


EA = 1000.0 * np.pi * 0.25
SPHERE_CASE = dict(A=np.array([-30.0, 5.0, 8.0]), B=np.array([25.0, 6.0, -9.0]),
                   c=np.array([1.0, -2.0, 0.5]), r=10.0)
CYL_CASE = dict(A=np.array([-30.0, 2.0, 20.0]), B=np.array([30.0, 3.0, 60.0]),
                a=np.array([0.0, 0.0, -5.0]), b=np.array([0.0, 0.0, 5.0]), r=8.0)


def _over(kind):
    """Two fixed ends, a string over one fixed obstacle, rest length 0.9 × the
    closed-form path: (model, closed-form length)."""
    bld = ModelBuilder(f"over {kind}")
    if kind == "sphere":
        cs = SPHERE_CASE
        A, B = cs["A"], cs["B"]
        bld.add_node("c", cs["c"], fixed=True)
        bld.add_sphere("ball", "c", cs["r"])
        L = _sphere_closed_form(A, B, cs["c"], cs["r"])
    else:
        cs = CYL_CASE
        A, B = cs["A"], cs["B"]
        bld.add_node("a", cs["a"], fixed=True)
        bld.add_node("b", cs["b"], fixed=True)
        bld.add_bone("drum", "a", "b", cs["r"], shape="cylinder")
        u = (cs["b"] - cs["a"]) / np.linalg.norm(cs["b"] - cs["a"])
        L = _cylinder_closed_form(A, B, cs["a"], u, cs["r"])
    bld.add_node("A", A, fixed=True)
    bld.add_node("B", B, fixed=True)
    bld.add_string("s", "A", "B", modulus=1000.0, radius=0.5, rest_length=0.9 * L, segments=16)
    return bld.finalize(), L


@pytest.mark.parametrize("string_model", ["exact", "chain"])
@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
def test_string_over_each_kind_is_its_closed_form(kind, string_model, monkeypatch):
    """A string between two fixed ends over a sphere (great circle) or over a
    cylinder whose helix runs far past both of its nodes (the infinite
    cylinder): the solved length is the closed form, the tension EA (L/L0 − 1),
    the obstacle takes what the ends do not (its nodes' reactions), and the
    polyline oracle (which shares no code) finds the same length."""
    model, L = _over(kind)
    monkeypatch.setenv("TI_TENDON_STRINGS", string_model)
    r = solve(model, max_iter=200_000)
    assert bool(r.converged[0]), r.to_dict().get("diagnostics")
    k = model.element_index("s")
    # (chain: particles held on the surface to the contact tolerance, measured
    # 8e-5 short over the sphere; exact: the path itself)
    tol = 1e-9 if string_model == "exact" else 5e-4
    assert r.length[0, k] == pytest.approx(L, rel=tol)
    assert r.tension[0, k] == pytest.approx(EA * (L / (0.9 * L) - 1.0), rel=10 * tol)
    ia, ib = model.node_index("A"), model.node_index("B")
    ends = r.reaction[0, ia] + r.reaction[0, ib]
    np.testing.assert_allclose(r.bone_contact_force[0, 0], ends, atol=1e-5 * r.tension[0, k])
    bone_nodes = sorted(set(model.bone_nodes[0]))
    np.testing.assert_allclose(r.reaction[0, bone_nodes].sum(axis=0), -ends,
                               atol=1e-5 * r.tension[0, k])
    d = r.to_dict()
    assert d["bones"][model.bone_names[0]]["shape"] == kind
    if kind == "sphere":
        cs = SPHERE_CASE
        caps = [(cs["c"], cs["c"], cs["r"])]
    else:   # the infinite cylinder as a capsule reaching far past the path
        cs = CYL_CASE
        u = cs["b"] - cs["a"]
        caps = [(cs["a"] - 100 * u, cs["b"] + 100 * u, cs["r"])]
    ref = oracle.shortest_path(cs["A"], cs["B"], caps, tol=1e-8)
    assert ref["length"] == pytest.approx(L, abs=1e-5)


def test_cylinder_differs_from_the_capsule_on_its_nodes():
    """The cylinder is infinite: the case's helix runs 15–55 mm past its nodes
    (z ∈ [−5, 5]), where the capsule on the same nodes is not met (its chord),
    and a point beyond its ends is pushed out radially, not towards the end node."""
    cs = CYL_CASE
    cyl = wrapping.bone_wrap(cs["A"], cs["B"], cs["a"], cs["b"], cs["r"], 0, CYLINDER)
    cap = wrapping.bone_wrap(cs["A"], cs["B"], cs["a"], cs["b"], cs["r"], 0, CAPSULE)
    assert cyl[6] and not cap[6]
    assert cyl[0] > np.linalg.norm(cs["B"] - cs["A"]) + 0.5 and min(cyl[4][2], cyl[5][2]) > 15
    assert cyl[3] > 2.0   # its push lands far along the axis (the lever rule beyond b)
    x = np.array([3.0, 4.0, 40.0])
    assert physics.bone_surface_point(x, cs["a"], cs["b"], cs["r"], CYLINDER)[2] == \
        pytest.approx(5.0)
    assert physics.bone_surface_point(x, cs["a"], cs["b"], cs["r"], CAPSULE)[2] == \
        pytest.approx(np.linalg.norm(x - cs["b"]))


def test_sphere_wrap_is_a_great_circle_of_its_points():
    """The points of a sphere wrap lie outside the sphere, on it between the
    tangent points, in the plane of the centre and the ends."""
    cs = SPHERE_CASE
    pts = wrapping.bone_wrap_points(cs["A"], cs["B"], cs["c"], cs["c"], cs["r"],
                                    np.linspace(0, 1, 401), 0, SPHERE)
    rad = np.linalg.norm(pts - cs["c"], axis=1)
    assert rad.min() == pytest.approx(cs["r"], rel=1e-9)
    assert np.sum(np.abs(rad - cs["r"]) < 1e-7) >= 2
    nrm = np.cross(cs["A"] - cs["c"], cs["B"] - cs["c"])
    assert np.max(np.abs((pts - cs["c"]) @ nrm)) < 1e-9 * np.linalg.norm(nrm) * 40
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    assert seg == pytest.approx(_sphere_closed_form(cs["A"], cs["B"], cs["c"], cs["r"]),
                                rel=1e-5)


TOML = """
name = "kinds"
[[nodes]]
name = "a"
position = [0, 0, -5]
fixed = true
[[nodes]]
name = "b"
position = [0, 0, 5]
fixed = true
[[nodes]]
name = "c"
position = [40, 0, 0]
fixed = true
[[nodes]]
name = "e"
position = [0, 40, 0]
fixed = true
[[nodes]]
name = "f"
position = [-40, 20, 0]
fixed = true
[[bones]]
name = "cap"
nodes = ["a", "b"]
radius = 4
[[bones]]
name = "drum"
nodes = ["a", "e"]
radius = 3
shape = "cylinder"
[[bones]]
name = "ball"
nodes = ["c"]
radius = 5
shape = "sphere"
[[strings]]
name = "s"
nodes = ["f", "c"]
modulus = 1000
radius = 0.5
"""


def test_model_file_with_each_shape_round_trips(tmp_path):
    """Each shape read from a model file, written back and read again: the
    same kinds, nodes and radii; the sphere's centre is kept out of contact and
    has no rod (it is no element)."""
    m = model_from_dict(__import__("tomllib").loads(TOML), "kinds.toml")
    assert m.bone_shapes == ("capsule", "cylinder", "sphere")
    assert list(m.bone_kind) == [CAPSULE, CYLINDER, SPHERE]
    c = m.node_index("c")
    assert list(m.bone_nodes[2]) == [c, c]
    assert "ball" not in m.element_names and not m.contact[c]
    path = tmp_path / "again.toml"
    path.write_text(model_to_toml(m))
    again = load_model(path)
    assert again.bone_names == m.bone_names
    np.testing.assert_array_equal(again.bone_kind, m.bone_kind)
    np.testing.assert_array_equal(again.bone_nodes, m.bone_nodes)
    np.testing.assert_array_equal(again.bone_radius, m.bone_radius)
    # a capsule-only model's file is unchanged: no shape key written
    assert model_to_toml(m).count("shape =") == 2


@pytest.mark.parametrize("edit, message", [
    (('shape = "sphere"', 'shape = "cube"'), "shape must be one of 'capsule', 'sphere', "
                                              "'cylinder', got 'cube'"),
    (('nodes = ["c"]', 'nodes = ["c", "a"]'), "a sphere names one node"),
    (('shape = "cylinder"', 'shape = "sphere"'), "a sphere names one node"),
    (('shape = "sphere"', 'shape = "sphere"\nmodulus = 5'), "a sphere has no rod"),
])
def test_bad_shape_is_a_one_line_model_error(edit, message):
    doc = __import__("tomllib").loads(TOML.replace(*edit))
    with pytest.raises(ModelError) as err:
        model_from_dict(doc, "kinds.toml")
    assert message in str(err.value) and "\n" not in str(err.value)
    assert str(err.value).startswith("kinds.toml: bone ")


def test_builder_checks_shapes():
    b = ModelBuilder("x")
    b.add_node("a", [0, 0])
    b.add_node("b", [10, 0], fixed=True)
    with pytest.raises(ModelError, match="add_sphere"):
        b.add_bone("bone", "a", "b", 2.0, shape="sphere")
    with pytest.raises(ModelError, match="shape must be one of"):
        b.add_bone("bone", "a", "b", 2.0, shape="Capsule")
    b.add_sphere("ball", "a", 2.0)
    with pytest.raises(ModelError, match="duplicate"):
        b.add_sphere("ball", "b", 2.0)
    b.add_node("s", [0, 10], fixed=True)
    b.add_string("str", "s", "b", modulus=10, radius=1)
    with pytest.raises(ModelError, match="centre node 'a' is free and has no element"):
        b.finalize()


def test_cli_exits_2_on_an_unknown_shape(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(TOML.replace('shape = "cylinder"', 'shape = "torus"'))
    p = subprocess.run([sys.executable, "-m", "ti_tendon.cli", "solve", str(bad)],
                       capture_output=True, text=True, timeout=300,
                       env=dict(__import__("os").environ, TI_SKIP_VERSION_CHECK="ON"))
    assert p.returncode == 2, p.stderr
    assert "shape must be one of" in p.stderr and "'torus'" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_mujoco_wrap_agrees_where_installed():
    """MuJoCo's sphere and cylinder wrap (mju_wrap, a spatial tendon over a
    wrapping geom) as an independent oracle, where a real MuJoCo is installed
    (it is no dependency: skipped otherwise)."""
    mujoco = pytest.importorskip("mujoco")
    if not hasattr(mujoco, "MjModel"):
        pytest.skip("this 'mujoco' is not the simulator")
    for kind, geom, case in (("sphere", "sphere", SPHERE_CASE), ("cylinder", "cylinder", CYL_CASE)):
        if kind == "sphere":
            pos, size, L = case["c"], f"{case['r']}", _sphere_closed_form(
                case["A"], case["B"], case["c"], case["r"])
        else:
            pos, size = 0.5 * (case["a"] + case["b"]), f"{case['r']} 1"
            L = _cylinder_closed_form(case["A"], case["B"], case["a"], np.array([0, 0, 1.0]),
                                      case["r"])
        side = 1.2 * case["r"] * np.array([0.0, 1.0, 0.0]) + pos
        xml = f"""<mujoco><worldbody>
          <site name="A" pos="{' '.join(map(str, case['A']))}"/>
          <site name="B" pos="{' '.join(map(str, case['B']))}"/>
          <site name="side" pos="{' '.join(map(str, side))}"/>
          <geom name="g" type="{geom}" size="{size}" pos="{' '.join(map(str, pos))}"/>
          </worldbody><tendon><spatial name="t"><site site="A"/>
          <geom geom="g" sidesite="side"/><site site="B"/></spatial></tendon></mujoco>"""
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        assert d.ten_length[0] == pytest.approx(L, rel=1e-6)

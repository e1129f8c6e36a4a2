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

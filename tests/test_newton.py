"""Newton's method: against the relaxation and closed forms where the oracle
does not reach (slack strings, rods in compression, mechanisms), and `auto`."""
import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon.builder import ModelBuilder
from ti_tendon.solvers import Newton


def _lattice(n=40, seed=0):
    from ti_tendon.bench import _lattice_problem
    return _lattice_problem(n, seed)


def test_newton_equals_relaxation_on_ga_lattices():
    """GA lattices (many slack links, nodes hanging on slack strings only):
    tensions and reactions agree; positions only where equilibrium determines them."""
    lattice, rest, child, loads = _lattice(60)
    m = lattice.model
    newton = tt.solve(m, rest_length=rest, loads=loads, method="newton", tol=1e-9)
    relax = tt.solve(m, rest_length=rest, loads=loads, method="relax", tol=1e-9)
    assert newton.converged.all() and relax.converged.all()
    assert not newton.fallback.any()
    assert newton.iterations.max() <= Newton.MAX_ITER
    scale = np.abs(loads).max()
    assert np.abs(newton.reaction - relax.reaction).max() <= 1e-6 * scale
    assert np.abs(newton.tension - relax.tension).max() <= 1e-6 * scale
    # a node is determined when a taut string touches it (taut beyond round-off:
    # a node hanging on slack strings may see 1e-10 N)
    taut = relax.tension_internal > 1e-6 * scale
    held = np.zeros(relax.positions.shape[:2], bool)
    for e, (a, b) in enumerate(m.ends):
        held[:, a] |= taut[:, e]
        held[:, b] |= taut[:, e]
    diff = np.linalg.norm(newton.positions - relax.positions, axis=2)
    assert diff[held].max() <= 1e-5   # mm: compliance × the 1e-9 relative tolerance
    assert (~held).any()          # the case matters: some nodes are undetermined


def test_warm_start_child_in_equilibrium_takes_no_iteration():
    """A child whose mutated link is slack at its parent's equilibrium and got
    longer is already in equilibrium: 0 iterations."""
    lattice, rest, _, loads = _lattice(30, seed=3)
    m = lattice.model
    parent = tt.solve(m, rest_length=rest, loads=loads, method="newton")
    slack = parent.slack[0]
    k = int(np.nonzero(slack)[0][0])
    child = rest.copy()
    child[:, k] *= 1.01
    warm = tt.solve(m, rest_length=child, loads=loads, state=parent, method="newton")
    still = parent.slack[:, k]
    assert still.any()
    assert np.all(warm.iterations[still] == 0) and warm.converged.all()


def _rod_truss(compressed: bool):
    """Two rods from the wall to a hub, loaded so that the lower one is compressed:
    closed form by statics (a two-bar truss)."""
    b = ModelBuilder("truss")
    b.add_node("top", [0, 50], fixed=True)
    b.add_node("bottom", [0, -50], fixed=True)
    b.add_node("hub", [100, 0])
    b.add_rod("upper", "top", "hub", modulus=1000, radius=2.0)
    b.add_rod("lower", "bottom", "hub", modulus=1000, radius=2.0)
    b.add_load("hub", [0, -10] if compressed else [0, 10])
    return b.finalize()


@pytest.mark.parametrize("compressed", [True, False])
def test_rods_in_compression(compressed):
    """A rod in compression makes the energy non-convex along its buckling
    direction only in 3-D; the answer must match the truss's statics either way."""
    m = _rod_truss(compressed)
    r = tt.solve(m, method="newton", tol=1e-10)
    assert r.converged[0]
    # statics of the (nearly rigid) truss: ±10 N · L/(2·50)
    t_up, t_low = r.tension[0]
    length = np.hypot(100, 50)
    expect = 10.0 * length / 100.0
    sign = 1 if compressed else -1
    assert t_up == pytest.approx(sign * expect, rel=1e-3)
    assert t_low == pytest.approx(-sign * expect, rel=1e-3)
    ref = tt.solve(m, method="relax", tol=1e-10)
    assert np.allclose(r.reaction, ref.reaction, atol=1e-8)


def test_mechanism_reported_not_answered():
    """A loaded pair of nodes tied to nothing fixed has no equilibrium."""
    b = ModelBuilder("mechanism")
    b.add_node("p", [0, 0])
    b.add_node("q", [50, 0])
    b.add_string("s", "p", "q", modulus=1000, radius=0.5)
    b.add_load("q", [5, 0])
    r = tt.solve(b.finalize(), method="newton", max_iter=2000)
    assert not r.converged[0]
    assert "mechanism" in r.to_dict()["diagnostics"]


def test_auto_picks_a_method_that_applies(v_model):
    m_bone = tt.load("wrap")
    assert not Newton.applies(m_bone)
    assert tt.solve(m_bone, method="auto", max_iter=50).method in ("relax", "jacobi")
    assert Newton.applies(v_model)
    r = tt.solve(v_model)
    assert r.method == "newton" and r.converged[0]
    with pytest.raises(ValueError):
        tt.solve(m_bone, method="newton")

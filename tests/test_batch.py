"""Batched solves, precision, warm start and force balance."""
from __future__ import annotations

import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon.io import load_model
from conftest import v_closed_form


def assert_same(rb, b, r1, rtol=1e-12):
    """Network b of batched result rb equals the single result r1."""
    assert bool(rb.converged[b]) == bool(r1.converged[0])
    assert rb.iterations[b] == r1.iterations[0]
    for name in ("positions", "tension_internal", "reaction", "node_force"):
        got, want = getattr(rb, name)[b], getattr(r1, name)[0]
        scale = max(np.abs(want).max(), 1e-300)
        assert np.abs(got - want).max() <= rtol * scale, name


def variations(model, rng, B):
    rest = model.named_rest_lengths() * rng.uniform(0.995, 1.005, size=(B, model.n_elements))
    loads = model.loads[: model.n_user_nodes] * rng.uniform(0.8, 1.2, size=(B, 1, 1))
    pos = model.positions[: model.n_user_nodes] + np.where(
        model.fixed[: model.n_user_nodes, None], rng.normal(scale=0.3, size=(B, model.n_user_nodes, 3)), 0.0)
    return rest, loads, pos


def test_batch_equals_one_by_one(make_random_network):
    model = make_random_network(0, dim=3)
    rng = np.random.default_rng(7)
    B = 5
    rest, loads, pos = variations(model, rng, B)
    rb = tt.solve(model, rest_length=rest, loads=loads, positions=pos)
    assert rb.batch == B
    assert rb.positions.shape == (B, model.n_nodes, 3)
    assert rb.tension.shape == (B, model.n_elements)
    assert rb.converged.all(), [rb.diagnostics(b) for b in range(B)]
    for b in range(B):
        r1 = tt.solve(model, rest_length=rest[b], loads=loads[b], positions=pos[b])
        assert_same(rb, b, r1)
        assert rb.to_dict(b) == r1.to_dict(0)
    # the networks really differ
    assert np.ptp(rb.tension[:, 0]) > 1e-3


def test_batch_positions_move_the_supports(v_model):
    """Per-network anchor spans via `positions`: each network meets its own closed form."""
    spans = np.array([35.0, 40.0, 45.0])
    pos = np.repeat(v_model.positions[None], 3, axis=0)
    pos[:, 0, 0], pos[:, 1, 0] = -spans, spans
    r = tt.solve(v_model, positions=pos)
    assert r.converged.all()
    for b, s in enumerate(spans):
        y, L, T = v_closed_form(half_span=s)
        assert r.positions[b, 2, 1] == pytest.approx(-y, rel=1e-6)
        np.testing.assert_allclose(r.tension[b], [T, T], rtol=1e-5)
        np.testing.assert_allclose(r.positions[b, :2], pos[b, :2], rtol=0, atol=0)


def test_convergence_is_decided_per_network(v_model):
    """One network that cannot converge (links too long to tighten) does not
    hold back, or change, the others; an unloaded one converges at once."""
    rest = np.array([[50.0, 50.0], [50.0, 50.0], [1e9, 1e9], [50.0, 50.0]])
    loads = np.zeros((4, 3, 3))
    loads[0, 2] = [0, -10, 0]
    loads[1, 2] = [3, -100, 0]
    loads[2, 2] = [0, -10, 0]
    # the relaxation's capped steps never reach the (real) equilibrium of strings
    # 1e9 mm long, hanging 1e7 mm below; Newton does (tests/test_newton.py)
    r = tt.solve(v_model, rest_length=rest, loads=loads, max_iter=5000, method="relax")
    assert r.converged.tolist() == [True, True, False, True]
    assert r.iterations[2] == 5000
    assert r.iterations[3] == 0 and r.residual[3] == 0.0       # unloaded, unstressed
    assert r.tolerance[3] == pytest.approx(1e-9)
    for b in (0, 1):
        assert_same(r, b, tt.solve(v_model, rest_length=rest[b], loads=loads[b], method="relax"))
    assert "mechanism" in r.diagnostics(2)
    assert "diagnostics" not in r.to_dict(0)


# --- warm start --------------------------------------------------------------------
def test_warm_start_from_equilibrium_needs_no_sweeps(make_random_network):
    model = make_random_network(3, dim=3)
    cold = tt.solve(model)
    assert cold.converged[0] and cold.iterations[0] > 3
    warm = tt.solve(model, state=cold)
    assert warm.converged[0]
    assert warm.iterations[0] <= 1
    np.testing.assert_allclose(warm.positions, cold.positions, rtol=0, atol=1e-9)
    # a State works as well as a Result
    again = tt.solve(model, state=tt.State(cold.positions, cold.state.velocity,
                                           cold.state.momentum_count))
    assert again.converged[0] and again.iterations[0] <= 1


def test_warm_start_child_converges_in_few_sweeps(make_random_network):
    """A child one link away from its converged parent (the inference pattern)."""
    model = make_random_network(4, dim=3)
    parent = tt.solve(model)
    assert parent.converged[0]
    rest = model.named_rest_lengths().copy()
    rest[5] *= 1.002
    cold = tt.solve(model, rest_length=rest)
    warm = tt.solve(model, rest_length=rest, state=parent)
    assert cold.converged[0] and warm.converged[0]
    assert warm.iterations[0] < cold.iterations[0]
    assert warm.iterations[0] <= 0.7 * cold.iterations[0]
    peak = np.linalg.norm(model.loads, axis=1).max()
    np.testing.assert_allclose(warm.tension, cold.tension, rtol=0,
                               atol=1e-5 * max(peak, np.abs(cold.tension).max()))


def test_warm_start_with_moved_supports(v_model):
    """`state` plus `positions`: start from the parent's equilibrium, with the
    fixed nodes where `positions` puts them (here: a wider span)."""
    parent = tt.solve(v_model)
    pos = v_model.positions.copy()
    pos[0, 0], pos[1, 0] = -45.0, 45.0
    child = tt.solve(v_model, state=parent, positions=pos)
    assert child.converged[0]
    np.testing.assert_array_equal(child.positions[0, :2], pos[:2])
    y, L, T = v_closed_form(half_span=45.0)
    assert child.positions[0, 2, 1] == pytest.approx(-y, rel=1e-6)
    np.testing.assert_allclose(child.tension[0], [T, T], rtol=1e-5)


def test_warm_start_batch_from_batch(make_random_network):
    model = make_random_network(0, dim=2)
    rng = np.random.default_rng(3)
    rest, loads, _ = variations(model, rng, 3)
    first = tt.solve(model, rest_length=rest, loads=loads)
    assert first.converged.all()
    again = tt.solve(model, rest_length=rest, loads=loads, state=first)
    assert again.converged.all() and again.iterations.max() <= 1
    with pytest.raises(ValueError):
        tt.solve(model, rest_length=np.vstack([rest, rest]), state=first)   # B mismatch


# --- force balance -------------------------------------------------------------------
def balance_error(r, b=0):
    return np.abs(r.reaction[b].sum(axis=0) + r.loads[b].sum(axis=0)).max()


def balance_bound(r, b=0):
    return int((~r.model.fixed).sum()) * r.tolerance[b]


@pytest.mark.parametrize("which", ["v_pair", "wrap", "random-2d", "random-3d"])
def test_force_balance(models_dir, make_random_network, which):
    """Σ reactions + Σ loads = 0 (to the residual left on the free nodes), bones
    included: their contact forces reach the reactions of their end nodes."""
    if which in ("v_pair", "wrap"):
        model = load_model(models_dir / f"{which}.toml")
    else:
        model = make_random_network(4, dim=int(which[-2]))
    r = tt.solve(model)
    assert r.converged[0]
    assert balance_error(r) <= balance_bound(r)
    assert np.abs(r.reaction[0][~model.fixed]).max(initial=0.0) == 0.0
    # and the same through the JSON dict
    d = r.to_dict()
    total = sum(np.array(n["reaction"]) for n in d["nodes"].values() if "reaction" in n)
    assert np.abs(total + r.loads[0].sum(axis=0)).max() <= balance_bound(r)


def test_force_balance_batched(make_random_network):
    model = make_random_network(0, dim=3)
    rest, loads, pos = variations(model, np.random.default_rng(11), 4)
    r = tt.solve(model, rest_length=rest, loads=loads, positions=pos)
    for b in range(4):
        assert r.converged[b]
        assert balance_error(r, b) <= balance_bound(r, b)


# --- bad batched overrides ------------------------------------------------------------
@pytest.mark.parametrize("kw", [
    dict(rest_length=np.ones((2, 3))),                 # wrong element count
    dict(rest_length=[[50.0, -1.0]]),                  # non-positive
    dict(rest_length=[[50.0, np.nan]]),                # non-finite
    dict(modulus=[[1000.0, 0.0]]),
    dict(loads=np.full((1, 3, 3), np.inf)),
    dict(loads=np.zeros((1, 4, 3))),                   # wrong node count
    dict(positions=np.zeros((2, 3, 2))),               # not 3-D points
    dict(rest_length=np.full((2, 2), 50.0), loads=np.zeros((3, 3, 3))),   # batch sizes
    dict(method="gauss-seidel"),
    dict(precision="f16"),
    dict(arch="tpu"),
    dict(max_iter=-1),
])
def test_bad_overrides_raise(v_model, kw):
    with pytest.raises((ValueError, RuntimeError)):
        tt.solve(v_model, **kw)


# --- f32 (grouped last: one re-initialisation of Taichi) -----------------------------
@pytest.mark.f32
def test_f32_agrees_with_f64_to_its_precision(v_model, make_random_network, models_dir):
    models = (v_model, make_random_network(0, dim=3), load_model(models_dir / "wrap.toml"))
    ref = [tt.solve(m, precision="f64") for m in models]     # all f64 first: one switch
    for model, r64 in zip(models, ref):
        r32 = tt.solve(model, precision="f32")
        assert r32.precision == "f32" and r64.precision == "f64"
        assert r32.converged[0] and r64.converged[0]
        peak = np.linalg.norm(model.loads, axis=1).max()
        assert r32.tolerance[0] == pytest.approx(1e-3 * peak, rel=1e-6)
        # Each node is balanced to the tolerance, so along a sliding chain of n
        # segments the tension may drift by up to n × tolerance.
        chain = max(e.segments for e in model.elements)
        scale_t = np.abs(r64.tension_internal[0]).max()
        allowed = 1e-3 * scale_t + chain * r32.tolerance[0]
        assert np.abs(r32.tension_internal[0] - r64.tension_internal[0]).max() <= allowed
        scale_r = np.abs(r64.reaction[0]).max()
        assert np.abs(r32.reaction[0] - r64.reaction[0]).max() <= 1e-3 * scale_r + allowed
        span = np.ptp(r64.positions[0], axis=0).max()
        assert np.abs(r32.positions[0] - r64.positions[0]).max() <= 1e-4 * span * chain


@pytest.mark.f32
def test_f32_batch_equals_one_by_one(make_random_network):
    model = make_random_network(0, dim=3)
    rest, loads, pos = variations(model, np.random.default_rng(7), 3)
    rb = tt.solve(model, rest_length=rest, loads=loads, positions=pos, precision="f32")
    assert rb.converged.all()
    for b in range(3):
        r1 = tt.solve(model, rest_length=rest[b], loads=loads[b], positions=pos[b],
                      precision="f32")
        assert_same(rb, b, r1, rtol=1e-6)

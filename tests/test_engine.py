"""The solver API (Params / State / solver objects) and the specialised planar
kernel against the general one on the same batch."""
import os

import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon import runtime
from ti_tendon.solver import make_params, make_state
from ti_tendon.solvers import Newton, Relaxation, SolverOptions


def _batch(make_random_network, b=12):
    model = make_random_network(5, dim=2, n_free=5, n_links=5)
    rng = np.random.default_rng(0)
    named = model.named_rest_lengths()
    rest = named[None] * rng.uniform(0.97, 1.03, (b, named.size))
    loads = np.repeat(model.loads[None], b, axis=0) * rng.uniform(0.2, 2.0, (b, 1, 1))
    return model, rest, loads


def test_planar_kernel_equals_general_kernel(make_random_network):
    runtime.ensure()
    model, rest, loads = _batch(make_random_network)
    params, start = make_params(model, rest_length=rest, loads=loads)
    state = make_state(model, params, start)
    general = Relaxation(SolverOptions(tol=1e-8), kernel="general").solve(model, params, state)
    planar = Relaxation(SolverOptions(tol=1e-8), kernel="planar").solve(model, params, state)
    assert general.converged.all() and planar.converged.all()
    # same algorithm: the same sweeps, answers equal to rounding
    assert np.array_equal(general.iterations, planar.iterations)
    assert np.abs(general.positions - planar.positions).max() <= 1e-9
    assert np.abs(general.tension - planar.tension).max() <= 1e-9
    assert np.abs(general.reaction - planar.reaction).max() <= 1e-9
    # the start state is the caller's: no solver writes into it
    assert np.array_equal(state.positions, params.supports)


def test_planar_kernel_refuses_what_it_cannot_solve():
    runtime.ensure()
    m = tt.load("wrap")
    params, start = make_params(m)
    with pytest.raises(ValueError, match="planar"):
        Relaxation(kernel="planar").solve(m, params, make_state(m, params, start))


def test_solver_objects_match_solve(make_random_network):
    """`ti_tendon.solve` is a thin layer over Params, State and one solver object."""
    runtime.ensure()
    model, rest, loads = _batch(make_random_network, b=4)
    params, start = make_params(model, rest_length=rest, loads=loads)
    state = make_state(model, params, start)
    assert Newton.applies(model, params, state)
    direct = Newton(SolverOptions()).solve(model, params, state)
    via = tt.solve(model, rest_length=rest, loads=loads)
    assert via.method == "newton"
    assert np.array_equal(direct.positions, via.positions)
    assert np.array_equal(direct.iterations, via.iterations)
    # warm start with the solver objects: the Result's state
    again = Newton(SolverOptions()).solve(model, params, direct.state)
    assert np.all(again.iterations == 0) and again.converged.all()


def test_callback_chunks_do_not_change_the_relaxation():
    """A recording's callback splits the relaxation into launches; the answer and the
    sweep count are the same as one launch (wrap: 1,628 sweeps, bone contact)."""
    m = tt.load("wrap")
    whole = tt.solve(m, method="relax")
    for every in (1, 7, 200):
        seen = []
        r = tt.solve(m, method="relax", callback=lambda sweep, *a: seen.append(sweep),
                     callback_every=every)
        assert r.iterations[0] == whole.iterations[0]
        assert np.array_equal(r.positions, whole.positions)
        assert seen[0] == min(every, whole.iterations[0]) and seen[-1] == whole.iterations[0]


def test_exact_strings_bound_launches_are_taichis_own(monkeypatch):
    """Exact strings run three kernels a sweep, their arguments bound once
    (`ti_tendon.solvers.launch`, which reaches into Taichi 1.7.4's launch):
    the same sweeps and the same bits as Taichi's own launches, and as a run
    that a callback splits into chunks."""
    from ti_tendon.solvers import launch, relaxation

    runtime.ensure()
    m = tt.load("wrap")
    params, start = make_params(m)
    state = make_state(m, params, start)

    def solve(**kw):
        return Relaxation(SolverOptions(), string_model="exact", **kw).solve(m, params, state)

    def chunked():
        seen = []
        r = solve(callback=lambda sweep, state, residual, tension:
                  seen.append((sweep, residual.copy())), callback_every=7)
        return r, seen

    whole = solve()
    assert whole.converged.all() and whole.iterations[0] > 20
    bound, bound_seen = chunked()
    monkeypatch.setattr(relaxation, "bind", launch.plain_launch)
    plain, plain_seen = chunked()
    for r in (plain, bound):
        assert np.array_equal(r.iterations, whole.iterations)
        assert np.array_equal(r.positions, whole.positions)
        assert np.array_equal(r.tension, whole.tension)
    # the residual at each chunk's end is the kernel's (its sweep, `it`, bound)
    assert [sweep for sweep, _ in bound_seen] == [sweep for sweep, _ in plain_seen]
    assert bound_seen[0][0] == 7 and bound_seen[-1][0] == whole.iterations[0]
    for (_, a), (_, b) in zip(bound_seen, plain_seen):
        assert np.array_equal(a, b) and a[0] > 0.0


def test_relaxation_stays_in_bounds_under_taichi_debug():
    """Every array access of the relaxation kernel in bounds (Taichi's debug mode
    checks each one, ``TI_DEBUG=1`` in a child process): a model without bones
    (its placeholder bone) and a finger network with bones, its strings the
    default exact ones (the three staged kernels).  It caught a read and a
    write of the bones' drift one row past a boneless model's bone axes
    (issue 22's skin)."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import numpy as np
        import ti_tendon as tt
        from ti_tendon import finger
        b = tt.ModelBuilder("two")
        b.add_node("a", [0, 0, 0], fixed=True)
        b.add_node("m", [10, 0, 0])
        b.add_node("c", [20, 0, 0], fixed=True)
        b.add_string("s1", "a", "m", modulus=100.0, area=1.0, rest_length=9.0)
        b.add_string("s2", "m", "c", modulus=100.0, area=1.0, rest_length=9.0)
        b.add_load("m", [0, -1, 0])
        m = b.finalize()
        r = tt.solve(m, method="relax", max_iter=2000, loads=np.stack([m.loads] * 3))
        assert r.converged.all()
        case = finger.with_loading(finger.networks("transverse_c2_l", "with_transverse")[0],
                                   next(iter(finger.LOADINGS)))
        tt.solve(case, method="relax", max_iter=300, loads=np.stack([case.loads] * 2),
                 positions=np.stack([case.positions] * 2))
        print("in bounds")
    """)
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON", TI_DEBUG="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=600)
    assert out.returncode == 0 and "in bounds" in out.stdout, out.stderr[-2000:]

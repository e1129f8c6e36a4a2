"""Physics written once: each ti.func twin against its NumPy twin on random inputs,
and the Model's derived arrays (no cache that goes stale)."""
import numpy as np
import pytest
import taichi as ti

from ti_tendon import ModelBuilder, paths, physics, runtime, solve, wrapping
from ti_tendon.kernels import physics as tp


@ti.kernel
def _elements(d: ti.types.ndarray(), rest: ti.types.ndarray(), k: ti.types.ndarray(),
              is_string: ti.types.ndarray(), law: ti.types.ndarray(), law_params: ti.types.ndarray(),
              slack_scale: float,
              t_out: ti.types.ndarray(), e_out: ti.types.ndarray(), k_out: ti.types.ndarray(),
              kpos_out: ti.types.ndarray(), tlin_out: ti.types.ndarray(),
              dt_out: ti.types.ndarray()):
    for i in range(d.shape[0]):
        v = ti.Vector([d[i, 0], d[i, 1], d[i, 2]])
        length = v.norm()
        n = v / length
        tlin_out[i] = tp.element_tension(length, rest[i], k[i], is_string[i] != 0)
        p = tp.law_params_at(law_params, i)
        t, dt = tp.element_tension_and_stiffness(length, rest[i], k[i], is_string[i] != 0,
                                                 law[i], p)
        t_out[i] = t
        dt_out[i] = dt
        e_out[i] = tp.element_energy(length, rest[i], k[i], is_string[i] != 0, law[i], p)
        slack = is_string[i] != 0 and t <= 0.0
        kb = tp.element_stiffness(n, length, t, dt, slack, slack_scale, False)
        kp = tp.element_stiffness(n, length, t, dt, slack, slack_scale, True)
        for c in ti.static(range(6)):
            k_out[i, c] = kb[c]
            kpos_out[i, c] = kp[c]


@ti.kernel
def _capsules(p: ti.types.ndarray(), a: ti.types.ndarray(), b: ti.types.ndarray(),
              r: ti.types.ndarray(), t_out: ti.types.ndarray(), s_out: ti.types.ndarray(),
              w_out: ti.types.ndarray()):
    for i in range(p.shape[0]):
        pi = ti.Vector([p[i, 0], p[i, 1], p[i, 2]])
        ai = ti.Vector([a[i, 0], a[i, 1], a[i, 2]])
        bi = ti.Vector([b[i, 0], b[i, 1], b[i, 2]])
        t = tp.capsule_parameter(pi, ai, bi)
        t_out[i] = t
        s = tp.capsule_surface_point(pi, ai, bi, r[i])
        for c in ti.static(range(3)):
            s_out[i, c] = s[c]
        w = tp.lever_weights(t)
        w_out[i, 0] = w[0]
        w_out[i, 1] = w[1]


@ti.kernel
def _solves(K: ti.types.ndarray(), r: ti.types.ndarray(), out3: ti.types.ndarray(),
            out2: ti.types.ndarray()):
    for i in range(K.shape[0]):
        p = ti.Vector([K[i, c] for c in ti.static(range(6))], dt=float)
        M = tp.unpack_sym3(p)
        v = tp.solve_sym3(M, ti.Vector([r[i, 0], r[i, 1], r[i, 2]]))
        for c in ti.static(range(3)):
            out3[i, c] = v[c]
        w = tp.solve_sym2(p[tp.XX], p[tp.YY], p[tp.XY], ti.Vector([r[i, 0], r[i, 1]]))
        out2[i, 0] = w[0]
        out2[i, 1] = w[1]


@pytest.fixture(scope="module", autouse=True)
def _taichi():
    runtime.ensure("cpu", "f64")


def _random_pieces(rng, n, by_the_end=False):
    """(a, b, r, p, q): n random capsules a–b of radius r and segments p → q
    with their ends outside them, within the capsule's length (a segment
    reaching past both ends of a bone is not modelled: Known limit in
    wrapping.wrapped_segment); ``by_the_end``: every other one from beside the
    cylinder by the end at a to beyond that end (across the rim)."""
    a = rng.normal(size=(n, 3)) * 10
    b = a + rng.normal(size=(n, 3)) * 30
    r = rng.uniform(2, 8, n)
    p = a + rng.uniform(-0.1, 1.1, (n, 1)) * (b - a) + rng.normal(size=(n, 3)) * 10
    q = p + rng.normal(size=(n, 3)) * 10
    if by_the_end:
        near = np.arange(n) % 2 == 1
        u = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
        side = np.cross(u, rng.normal(size=(n, 3)))
        side /= np.linalg.norm(side, axis=1)[:, None]
        rr = r[:, None]
        p[near] = (a + u * rng.uniform(0.2, 2.0, (n, 1)) * rr
                   + side * rng.uniform(1.2, 2.5, (n, 1)) * rr)[near]
        q[near] = (a - u * rng.uniform(0.3, 2.0, (n, 1)) * rr
                   - side * rng.uniform(0.0, 1.5, (n, 1)) * rr
                   + np.cross(u, side) * rng.uniform(-1.5, 1.5, (n, 1)) * rr)[near]
    _push_ends_out(p, q, a, b, r, rng)
    return a, b, r, p, q


def _push_ends_out(p, q, a, b, r, rng):
    """Segment ends inside their capsule moved out, in place, 0–3 mm off its surface."""
    for x in (p, q):
        s, nrm, dist = physics.capsule_surface_point(x, a, b, r)
        inside = dist < r
        x[inside] = s[inside] + nrm[inside] * rng.uniform(0, 3, (inside.sum(), 1))


def test_element_law_and_stiffness_twins():
    rng = np.random.default_rng(1)
    n = 600
    d = rng.normal(size=(n, 3)) * rng.uniform(1, 50, (n, 1))
    length = np.linalg.norm(d, axis=1)
    rest = length / rng.uniform(0.9, 1.08, n)   # slack, toe region, linear part; compression
    k = rng.uniform(1.0, 500.0, n)
    is_string = rng.random(n) < 0.6
    toe = np.where(is_string & (rng.random(n) < 0.5), 0.03, 0.0)
    law = np.where(toe > 0, physics.TOE, physics.LINEAR).astype(np.int32)
    params = np.zeros((n, physics.LAW_SLOTS))
    params[toe > 0] = physics.LAWS["toe"].values()
    for slack_scale in (1.0, 1e-3):
        t, e, K, Kp, tlin, dt = (np.zeros(n), np.zeros(n), np.zeros((n, 6)), np.zeros((n, 6)),
                                 np.zeros(n), np.zeros(n))
        _elements(d, rest, k, is_string.astype(np.int32), law, params, slack_scale,
                  t, e, K, Kp, tlin, dt)
        t_np, dt_np = physics.element_tension_and_stiffness(length, rest, k * rest, is_string,
                                                            law, params)
        scale = np.abs(t_np).max()
        assert np.allclose(t, t_np, rtol=1e-12, atol=1e-12 * scale)
        assert np.allclose(dt, dt_np, rtol=1e-12, atol=1e-12)
        assert np.allclose(tlin, physics.element_tension(length, rest, k * rest, is_string),
                           rtol=1e-13, atol=1e-12)
        strain = length / rest - 1
        assert np.any(t_np == 0) and np.any(t_np < 0) and np.any(t_np > 0)
        assert np.any((toe > 0) & (strain > 0) & (strain < 0.03))   # inside the toe
        assert np.any((toe > 0) & (strain > 0.03))                  # past it
        assert np.allclose(e, physics.element_energy(length, rest, k * rest, is_string, law,
                                                     params),
                           rtol=1e-11, atol=1e-10)
        slack = is_string & (t_np <= 0)
        for blocks, pos in ((K, False), (Kp, True)):
            ref = physics.element_stiffness(d / length[:, None], length, t_np, dt_np, slack,
                                            slack_scale, positive_geometric=pos)
            assert np.allclose(blocks, physics.pack_sym3(ref), rtol=1e-12, atol=1e-10)


def test_toe_law_closed_form():
    """The toe law: exponential up to the toe strain, linear with the modulus beyond,
    C¹ where they join, always more compliant than the linear law, and its energy
    and stiffness are the integral and derivative of its tension."""
    ea, L0, et, kshape = 785.4, 80.0, 0.03, 3.0
    strain = np.linspace(-0.01, 0.08, 9001)
    L = L0 * (1 + strain)
    toe_law = (physics.TOE, [et, kshape])
    t, dt = physics.element_tension_and_stiffness(L, L0, ea, True, *toe_law)
    toe = (strain > 0) & (strain <= et)
    want = ea * et * (np.exp(kshape * strain / et) - 1) / (kshape * np.exp(kshape))
    assert np.allclose(t[toe], want[toe], rtol=1e-12)
    t_et = ea * et * (1 - np.exp(-kshape)) / kshape
    assert np.allclose(t[strain > et], t_et + ea * (strain[strain > et] - et), rtol=1e-12)
    assert np.all(t[strain <= 0] == 0)
    assert np.all(t[strain > 0] < ea * strain[strain > 0])               # more compliant
    assert np.all(np.diff(t[strain > 0]) > 0)                              # monotone
    i = np.argmin(np.abs(strain - et))
    assert dt[i] == pytest.approx(ea / L0, rel=1e-3)                       # C¹ at the join
    assert np.allclose(np.gradient(t, L)[1:-1][strain[1:-1] > 1e-3],
                       dt[1:-1][strain[1:-1] > 1e-3], rtol=2e-3)
    w = physics.element_energy(L, L0, ea, True, *toe_law)
    assert np.allclose(np.gradient(w, L)[strain > 1e-3], t[strain > 1e-3], rtol=2e-3,
                       atol=1e-6)


def test_stiffness_is_the_hessian_of_the_energy():
    """The NumPy stiffness is the derivative of the element force (finite differences)."""
    rng = np.random.default_rng(2)
    for is_string in (True, False):
        for _ in range(20):
            d = rng.normal(size=3) * 20
            rest = np.linalg.norm(d) * rng.uniform(0.85, 1.15)
            if is_string:
                rest = np.linalg.norm(d) * rng.uniform(0.85, 0.99)   # taut: smooth there
            ea = 800.0

            def force(v):
                length = np.linalg.norm(v)
                return physics.element_tension(length, rest, ea, is_string) * v / length
            h = 1e-5   # (a rim crossing is a golden-section minimum: ~1e-8 mm of noise)
            fd = np.stack([(force(d + h * e) - force(d - h * e)) / (2 * h) for e in np.eye(3)],
                          axis=1)
            length = np.linalg.norm(d)
            K = physics.element_stiffness(d / length, length,
                                          physics.element_tension(length, rest, ea, is_string),
                                          ea / rest)
            assert np.allclose(K, fd, rtol=1e-6, atol=1e-6)


def test_capsule_and_lever_twins():
    rng = np.random.default_rng(3)
    n = 300
    a = rng.normal(size=(n, 3)) * 20
    b = a + rng.normal(size=(n, 3)) * 30
    p = a + rng.normal(size=(n, 3)) * 40
    r = rng.uniform(1, 10, n)
    t, s, w = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 2))
    _capsules(p, a, b, r, t, s, w)
    q, t_np = physics.capsule_closest_point(p, a, b)
    assert np.allclose(t, t_np, rtol=1e-13, atol=1e-14)
    assert np.any(t_np == 0) and np.any(t_np == 1) and np.any((t_np > 0) & (t_np < 1))
    s_np, n_np, _ = physics.capsule_surface_point(p, a, b, r)
    assert np.allclose(s, s_np, rtol=1e-12, atol=1e-10)
    # the surface point is at the radius from the axis, along the outward normal
    assert np.allclose(np.linalg.norm(s_np - q, axis=1), r)
    assert np.allclose(np.cross(s_np - q, p - q), 0, atol=1e-8)
    f = rng.normal(size=(n, 3))
    fa, fb = physics.lever_rule(f, t_np)
    assert np.allclose(w[:, :1] * f, fa) and np.allclose(w[:, 1:] * f, fb)
    # same resultant, and no moment about the point of application
    assert np.allclose(fa + fb, f)
    assert np.allclose(np.cross(a - q, fa) + np.cross(b - q, fb), 0, atol=1e-9)


def test_small_solves_twins():
    rng = np.random.default_rng(4)
    n = 200
    A = rng.normal(size=(n, 3, 3))
    K = A @ np.transpose(A, (0, 2, 1)) + 0.5 * np.eye(3)
    r = rng.normal(size=(n, 3))
    out3, out2 = np.zeros((n, 3)), np.zeros((n, 2))
    _solves(physics.pack_sym3(K), r, out3, out2)
    assert np.allclose(out3, np.linalg.solve(K, r[..., None])[..., 0], rtol=1e-10, atol=1e-12)
    assert np.allclose(out2, np.linalg.solve(K[:, :2, :2], r[:, :2, None])[..., 0],
                       rtol=1e-10, atol=1e-12)
    assert np.allclose(physics.unpack_sym3(physics.pack_sym3(K)), K)


def _two_strings():
    b = ModelBuilder("two strings")
    b.add_node("a", [0, 0], fixed=True)
    b.add_node("m", [50, 0])
    b.add_node("c", [100, 0], fixed=True)
    b.add_string("s1", "a", "m", modulus=1000, radius=0.5)
    b.add_string("s2", "m", "c", modulus=1000, radius=0.5)
    b.add_load("m", [0, -5])
    return b.finalize()


def test_derived_arrays_follow_rest_lengths():
    """The step cap is derived from the description: a copy with shorter rest
    lengths gets its own (a cache written into the model used to survive
    `with_rest_lengths`: 12.5 mm cached vs 5.0 mm fresh)."""
    m = _two_strings()
    solve(m)
    assert m.step_cap[1] == pytest.approx(12.5)
    short = m.with_rest_lengths([20.0, 20.0])
    assert short.step_cap[1] == pytest.approx(5.0)
    assert "_packed" not in short.extras and "_packed" not in m.extras
    # the incidence is the model's: node m has both strings, with opposite signs
    lo, hi = m.incidence_ptr[1], m.incidence_ptr[2]
    assert sorted(m.incidence_element[lo:hi]) == [0, 1]
    assert sorted(m.incidence_sign[lo:hi]) == [-1.0, 1.0]
    with pytest.raises(Exception):
        m.step_cap[0] = 1.0    # read-only


@ti.kernel
def _wraps(p: ti.types.ndarray(), q: ti.types.ndarray(), a: ti.types.ndarray(),
           b: ti.types.ndarray(), r: ti.types.ndarray(), side: ti.types.ndarray(),
           out: ti.types.ndarray(), guess: ti.types.ndarray(), guess_rim: ti.types.ndarray()):
    """`wrapped_segment_side` on rows i: out[i] = length, dir_p, dir_q, lever,
    wraps, straight ends, and the rim crossing's angle and rim (columns 11, 12)
    found from ``guess``/``guess_rim`` (rim 0: a full search)."""
    for i in range(p.shape[0]):
        pi = ti.Vector([p[i, 0], p[i, 1], p[i, 2]])
        qi = ti.Vector([q[i, 0], q[i, 1], q[i, 2]])
        ai = ti.Vector([a[i, 0], a[i, 1], a[i, 2]])
        bi = ti.Vector([b[i, 0], b[i, 1], b[i, 2]])
        length, dp, dq, lever, w, sp, sq, phi, rim = tp.wrapped_segment_side(
            pi, qi, ai, bi, r[i], side[i], guess[i], guess_rim[i])
        out[i, 11] = phi
        out[i, 12] = rim
        out[i, 9] = sp
        out[i, 10] = sq
        out[i, 0] = length
        for c in ti.static(range(3)):
            out[i, 1 + c] = dp[c]
            out[i, 4 + c] = dq[c]
        out[i, 7] = lever
        out[i, 8] = 1.0 if w else 0.0


def _wrap_rows(p, q, a, b, r, side, guess=None, guess_rim=None):
    """`_wraps` on rows of NumPy arrays: (n, 13), a full crossing search unless
    a guess is given."""
    n = len(p)
    out = np.zeros((n, 13))
    _wraps(p, q, a, b, r, np.asarray(side, float), out,
           np.zeros(n) if guess is None else np.asarray(guess, float),
           np.zeros(n, np.int32) if guess_rim is None else np.asarray(guess_rim, np.int32))
    return out


def test_wrapped_segment_twins_and_geometry():
    """The ti.func twin against NumPy on random segments near random capsules, and
    the NumPy one against geometry: never shorter than the chord, longer only
    where the chord cuts the capsule; the path's ends at the radius; its length
    the unrolled tangent–arc–tangent; the exact derivative of the length."""
    rng = np.random.default_rng(7)
    n = 400
    a = rng.normal(size=(n, 3)) * 10
    b = a + rng.normal(size=(n, 3)) * 30
    r = rng.uniform(2, 8, n)
    mid = a + rng.uniform(-0.2, 1.2, (n, 1)) * (b - a)
    p = mid + rng.normal(size=(n, 3)) * 12
    q = mid + rng.normal(size=(n, 3)) * 12
    # keep the ends outside the capsule
    _push_ends_out(p, q, a, b, r, rng)
    out = _wrap_rows(p, q, a, b, r, np.zeros(n))
    n_wrapped = 0
    for i in range(n):
        L, dp, dq, lev, tp_, tq_, w = wrapping.wrapped_segment(p[i], q[i], a[i], b[i], r[i])
        assert out[i, 8] == float(w)
        # across a rim the crossing point is a golden section polished by secant
        # steps on the exact slope: the directions agree to 1e-6 (measured 1.3e-8
        # at worst over these 400; 3e-5 with the golden section alone)
        crossing = len(wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i])[0]) > 1
        assert out[i, 0] == pytest.approx(L, rel=1e-11)
        assert np.allclose(out[i, 1:8], [*dp, *dq, lev], rtol=1e-9,
                           atol=1e-6 if crossing else 1e-9)
        chord = np.linalg.norm(q[i] - p[i])
        assert L >= chord * (1 - 1e-12)
        if not w:
            assert L == pytest.approx(chord)
            continue
        assert np.allclose(out[i, 9:11], [np.linalg.norm(tp_ - p[i]), np.linalg.norm(tq_ - q[i])],
                           rtol=1e-9, atol=1e-3 if crossing else 1e-9)
        n_wrapped += 1
        # tangent points at the radius from the axis line (cylinder) or an end
        # centre (sphere; the cylinder's formula is kept where its arc runs past
        # an end), reached along dir_p / dir_q
        u = (b[i] - a[i]) / np.linalg.norm(b[i] - a[i])
        for t_pt in (tp_, tq_):
            v = t_pt - a[i]
            to_line = np.linalg.norm(v - (v @ u) * u)
            to_end = min(np.linalg.norm(t_pt - a[i]), np.linalg.norm(t_pt - b[i]))
            assert min(abs(to_line - r[i]), abs(to_end - r[i])) <= 1e-9 * r[i]
        for x, t_pt, d in ((p[i], tp_, dp), (q[i], tq_, dq)):
            if np.linalg.norm(t_pt - x) > 1e-6:
                assert np.allclose((t_pt - x) / np.linalg.norm(t_pt - x), d, atol=1e-7)
        # the length's gradient in p is −dir_p (moving p along dir_p shortens it);
        # not checked across a rim, where the crossing point's search can switch
        # between two near-equal minima (Known limit in wrapping.wrapped_segment)
        if crossing:
            continue
        h = 1e-5   # (a rim crossing is a golden-section minimum: ~1e-8 mm of noise)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            Lp = wrapping.wrapped_segment(p[i] + e, q[i], a[i], b[i], r[i])[0]
            Lm = wrapping.wrapped_segment(p[i] - e, q[i], a[i], b[i], r[i])[0]
            assert (Lp - Lm) / (2 * h) == pytest.approx(-dp[k], abs=1e-4)
    assert n_wrapped > 40


def test_held_side_is_the_paths_sense_either_way():
    """A wrap held to the sense of rotation it has (`piece_side`) is the same
    shortest path, and so is the path run backwards held to the other sense —
    across a rim too, where the search for the crossing runs the cylinder from
    whichever end is on it (it once ran a reversed piece the long way round).
    Both twins."""
    rng = np.random.default_rng(5)
    n = 1000
    a = rng.normal(size=(n, 3)) * 10
    b = a + rng.normal(size=(n, 3)) * 30
    r = rng.uniform(2, 8, n)
    # ends either side of the capsule, near its ends (rim crossings)
    mid = a + rng.uniform(-0.2, 1.2, (n, 1)) * (b - a)
    off = rng.normal(size=(n, 3)) * 8
    p = mid + off + rng.normal(size=(n, 3)) * 3
    q = mid - off + rng.normal(size=(n, 3)) * 3
    _push_ends_out(p, q, a, b, r, rng)
    length = np.array([wrapping.wrapped_segment(p[i], q[i], a[i], b[i], r[i])[0]
                       for i in range(n)])
    side = np.array([paths.piece_side(p[i], paths.string_piece(
        p[i], q[i], [(a[i], b[i], r[i])]), [(a[i], b[i], r[i])]) for i in range(n)], float)
    wrapped = side != 0
    crossing = np.array([len(wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i])[0]) > 1
                         for i in range(n)])
    assert wrapped.sum() > 300 and (crossing & wrapped).sum() > 50
    held = _wrap_rows(p, q, a, b, r, side)
    back = _wrap_rows(q, p, a, b, r, -side)
    for i in np.flatnonzero(wrapped):
        for L in (wrapping.wrapped_segment(p[i], q[i], a[i], b[i], r[i], int(side[i]))[0],
                  wrapping.wrapped_segment(q[i], p[i], a[i], b[i], r[i], -int(side[i]))[0],
                  held[i, 0], back[i, 0]):
            assert L == pytest.approx(length[i], rel=1e-8)


def test_a_warm_rim_crossing_is_the_full_searchs():
    """Started from a nearby crossing angle (the piece one sweep earlier), the
    secant alone finds the rim crossing the full search finds, in both twins,
    with a fraction of its length evaluations; from a guess on the other rim,
    or too far off to converge, the full search runs and finds it too."""
    rng = np.random.default_rng(11)
    n = 1000
    a = rng.normal(size=(n, 3)) * 10
    b = a + rng.normal(size=(n, 3)) * 30
    r = rng.uniform(2, 8, n)
    mid = a + rng.choice([-0.05, 1.05], (n, 1)) * (b - a)     # near the ends: rims
    off = rng.normal(size=(n, 3)) * 8
    p = mid + off + rng.normal(size=(n, 3)) * 3
    q = mid - off + rng.normal(size=(n, 3)) * 3
    _push_ends_out(p, q, a, b, r, rng)
    cold = [wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i]) for i in range(n)]
    rows = np.array([i for i in range(n) if cold[i][2][1] != wrapping.RIM_NONE])
    assert len(rows) > 100
    phi = np.array([cold[i][2][0] for i in rows])
    rim = np.array([cold[i][2][1] for i in rows])
    p, q, a, b, r = p[rows], q[rows], a[rows], b[rows], r[rows]
    length = np.array([wrapping.wrapped_segment(p[i], q[i], a[i], b[i], r[i])[0]
                       for i in range(len(rows))])
    counted = {"n": 0}
    real = wrapping._wrap_around

    def counting(*args, **kw):
        counted["n"] += 1
        return real(*args, **kw)

    near = phi + rng.uniform(-0.02, 0.02, len(rows))
    for guess, guess_rim, warm in ((near, rim, True), (near, 3 - rim, False),
                                   (phi + 1.0, rim, False)):
        out = _wrap_rows(p, q, a, b, r, np.zeros(len(rows)), guess, guess_rim)
        assert np.allclose(out[:, 0], length, rtol=1e-12)        # the kernel's
        assert np.allclose(out[:, 11], phi, atol=1e-9) and np.array_equal(out[:, 12], rim)
        for i in range(0, len(rows), 10):                         # and NumPy's
            wrapping._wrap_around = counting
            try:
                counted["n"] = 0
                found = wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i],
                                               guess=(guess[i], guess_rim[i]))[2]
                warm_count = counted["n"]
                counted["n"] = 0
                wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i])
                cold_count = counted["n"]
            finally:
                wrapping._wrap_around = real
            assert found[0] == pytest.approx(phi[i], abs=1e-9) and found[1] == rim[i]
            if warm:
                assert warm_count < cold_count / 4
            elif guess_rim[i] != rim[i]:
                assert warm_count == cold_count


def test_a_held_wrap_in_a_plane_through_the_axis_takes_no_extra_turn():
    """A path in a plane through the bone's axis (its rotation about the axis
    is 0 up to rounding) held to either sense is the short path, not a full
    turn round the bone — both twins.  The finger's case: the proximal slip
    from C2 (dorsal midline of the proximal phalanx, r = 8 mm, MCP at the
    origin) over the PIP's end sphere to PS on the middle phalanx, flexed 45°,
    all in y = 0; C2 moved by ~0.01 mm.  Held always (before the fix), the
    kernel sent 5 % of these a full turn round the phalanx: 63.9 mm for 22.7
    (1,714 N for 100; the case chattered and never converged).  Past a quarter
    turn the held sense still counts: a wrap past half a turn goes on round."""
    a, b, r = np.array([0.0, 0.0, 0.0]), np.array([28.14284989, 0.0, -28.14284989]), 8.0
    c2, ps = np.array([26.73389796, 0.0, -15.42018946]), np.array([34.14284989, 0.0, -34.14284989])
    rng = np.random.default_rng(0)
    n = 2000
    p = c2 + np.column_stack([rng.normal(0, 0.01, n),
                              rng.choice([0.0, 1e-15, -1e-15, 1e-12, -1e-12], n),
                              rng.normal(0, 0.01, n)])
    q = np.tile(ps, (n, 1))
    A, B, R = np.tile(a, (n, 1)), np.tile(b, (n, 1)), np.full(n, r)
    short = np.array([wrapping.wrapped_segment(p[i], q[i], a, b, r)[0] for i in range(n)])
    assert np.all(short < 23.0)
    for side in (1, -1):
        held = _wrap_rows(p, q, A, B, R, np.full(n, float(side)))
        assert np.allclose(held[:, 0], short, rtol=1e-9)
        for i in range(0, n, 50):
            assert wrapping.wrapped_segment(p[i], q[i], a, b, r, side)[0] == pytest.approx(
                short[i], rel=1e-9)
    # ends 120° apart round the cylinder: held to the other sense, the long way
    p3 = np.array([15.0, 0.0, 9.0])
    q3 = np.array([15.0, 9.0 * np.sin(2 * np.pi / 3), 9.0 * np.cos(2 * np.pi / 3)])
    b3 = np.array([30.0, 0.0, 0.0])
    short3 = wrapping.wrapped_segment(p3, q3, a, b3, r)[0]
    both = sorted(wrapping.wrapped_segment(p3, q3, a, b3, r, s)[0] for s in (1, -1))
    assert both[0] == pytest.approx(short3, rel=1e-12)
    assert both[1] == pytest.approx(short3 + r * 2 * np.pi / 3, rel=1e-9)   # 240° − 120°


@ti.kernel
def _wrap_points(p: ti.types.ndarray(), q: ti.types.ndarray(), a: ti.types.ndarray(),
                 b: ti.types.ndarray(), r: ti.types.ndarray(), frac: ti.types.ndarray(),
                 out: ti.types.ndarray()):
    for i in range(p.shape[0]):
        x = tp.wrapped_segment_point(ti.Vector([p[i, 0], p[i, 1], p[i, 2]]),
                                     ti.Vector([q[i, 0], q[i, 1], q[i, 2]]),
                                     ti.Vector([a[i, 0], a[i, 1], a[i, 2]]),
                                     ti.Vector([b[i, 0], b[i, 1], b[i, 2]]), r[i], frac[i])
        for c in ti.static(range(3)):
            out[i, c] = x[c]


def test_a_chord_leaving_a_bone_from_a_point_on_it_does_not_wrap():
    """A node on a capsule's end sphere (to the contact tolerance, a hair inside)
    whose chord leaves outward touches the bone only at that end: both twins
    give the chord (a sampled finger's C1 on the metacarpal's head had its
    central band sent round the cylinder and back over the rim: 44.2 mm for
    a 26.3 mm chord).  Turned to leave inward, the same chord wraps."""
    a, b, r = np.array([-77.0, 0.0, 0.0]), np.zeros(3), 10.5
    on = r * np.array([np.cos(0.7), 0.0, np.sin(0.7)])
    normal = on / r
    tangent = np.array([np.sin(0.7), 0.0, -np.cos(0.7)])
    for depth in (0.0, 1e-12 * r, 1e-10 * r):
        p = on - depth * normal
        rows, want = [], []
        for tilt, wraps in ((0.04, False), (-0.3, True)):
            q = p + 26.0 * (tangent + tilt * normal) / np.linalg.norm(tangent + tilt * normal)
            length, *_, w = wrapping.wrapped_segment(p, q, a, b, r)
            assert w == wraps
            if wraps:
                assert length > 26.0 * (1 + 1e-6)
            else:
                assert length == pytest.approx(26.0, rel=1e-12)
            rows.append((p, q))
            want.append((length, w))
        out = _wrap_rows(np.array([x[0] for x in rows]), np.array([x[1] for x in rows]),
                         np.array([a, a]), np.array([b, b]), np.array([r, r]), np.zeros(2))
        np.testing.assert_allclose(out[:, 0], [w[0] for w in want], rtol=1e-11)
        assert list(out[:, 8]) == [float(w[1]) for w in want]


def test_wrapped_path_splits_at_its_points_and_crosses_rims():
    """A point of the path (`wrapped_segment_point`, and its twin) splits it into
    two paths whose lengths are ``frac`` and ``1 − frac`` of the whole — so
    re-spacing particles along it does not change the string's length — and is
    never inside the capsule; paths that cross the rim between a capsule's
    cylinder and an end sphere are among them."""
    rng = np.random.default_rng(11)
    n = 2000
    a, b, r, p, q = _random_pieces(rng, n)
    frac = rng.uniform(0.05, 0.95, n)
    out = np.zeros((n, 3))
    _wrap_points(p, q, a, b, r, frac, out)
    n_wrapped = n_crossing = 0
    for i in range(n):
        pieces = wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i])[0]
        x = wrapping.wrapped_segment_point(p[i], q[i], a[i], b[i], r[i], frac[i])
        np.testing.assert_allclose(out[i], x, atol=1e-3 if len(pieces) > 1 else 1e-9)
        if not pieces:
            np.testing.assert_allclose(x, p[i] + frac[i] * (q[i] - p[i]), atol=1e-12)
            continue
        n_wrapped += 1
        length = wrapping.wrapped_segment(p[i], q[i], a[i], b[i], r[i])[0]
        first = wrapping.wrapped_segment(p[i], x, a[i], b[i], r[i])[0]
        second = wrapping.wrapped_segment(x, q[i], a[i], b[i], r[i])[0]
        assert first + second == pytest.approx(length, rel=1e-5)
        assert first == pytest.approx(frac[i] * length, rel=1e-5)
        assert physics.capsule_surface_point(x, a[i], b[i], r[i])[2] >= r[i] * (1 - 1e-9)
        n_crossing += len(pieces) == 2
    assert n_wrapped > 100 and n_crossing > 5


def test_a_solved_wrap_samples_as_the_searched_one():
    """`wrapping.solved_wrap_points` — a piece's samples from its solved wrap
    (straight ends, end directions, rim crossing: what the exact-strings
    kernel leaves) without the crossing search — gives `bone_wrap_points`'
    points: on the cylinder, on an end sphere and across a rim.  (On the
    sensitivity study's 4,083 wrapped pieces, from the kernel's own scratch:
    within 2.1e-14 mm.)"""
    rng = np.random.default_rng(12)
    n = 600
    a, b, r, p, q = _random_pieces(rng, n, by_the_end=True)
    fracs = np.linspace(0.02, 0.98, 9)
    kinds = {"cylinder": 0, "sphere": 0, "rim": 0}
    for i in range(n):
        pieces, _, crossing = wrapping._capsule_wrap(p[i], q[i], a[i], b[i], r[i])
        if not pieces:
            continue
        length, dp, dq, _, tp, tq, _ = wrapping.wrapped_segment(p[i], q[i], a[i], b[i], r[i])
        solved = (length, float(np.linalg.norm(tp - p[i])), dp, float(np.linalg.norm(tq - q[i])),
                  dq, crossing)
        got = wrapping.solved_wrap_points(p[i], q[i], a[i], b[i], r[i], fracs, solved)
        want = wrapping.bone_wrap_points(p[i], q[i], a[i], b[i], r[i], fracs)
        np.testing.assert_allclose(got, want, atol=1e-9 * r[i])
        kinds["rim" if len(pieces) == 2 else "cylinder" if pieces[0][4] else "sphere"] += 1
    assert min(kinds.values()) >= 15, kinds   # (55 / 176 / 66)


def test_a_flexed_fingers_extensor_path_converges_quadratically():
    """The extensor of a flexed finger over the MCP (a state the exact-string
    relaxation reached; tests/data): its path crosses the metacarpal's rim and
    wraps the proximal phalanx.  With the wrap exact to ~1e-13 its bridge point
    converges quadratically to |∇L| < 1e-8; with the rim crossing found by
    golden section alone the directions were ~1e-6 off and the path stalled at
    |∇L| = 1.1e-3 (~0.1 N of its 100 N tension)."""
    import json
    from pathlib import Path
    fix = json.loads((Path(__file__).parent / "data" / "flexed_extensor_path.json").read_text())
    caps = [(np.array(a), np.array(b), r) for a, b, r in fix["capsules"]]
    bridges = [np.array(fix["bridge"])]
    gradients = []
    for _ in range(6):
        length, pieces, bridges, g, _ = paths.string_path(fix["start"], fix["end"], caps, bridges,
                                                         skip_b=fix["skip_end"], max_iter=1)
        gradients.append(g)
    assert [p[3] for p in pieces] == [0, 1]   # round the metacarpal, then the proximal phalanx
    assert len(wrapping._capsule_wrap(np.array(fix["start"]), bridges[0], *caps[0])[0]) == 2
    # quadratic: each step squares the gradient, down to where a step no longer
    # changes the length's last digit (T·|∇L| ~ 1e-6 N for 100 N)
    assert gradients[0] > 1e-4 and gradients[1] < 1e-2 * gradients[0]
    assert gradients[2] < 1e-2 * gradients[1] and min(gradients) < 1e-8
    # the length of the converged path against a fine polyline it bounds from below
    # (every chord of a convex wrap is inside it: the exact path is no longer)
    assert length < sum(p[0] for p in pieces) + 1e-12


def test_a_bridge_point_on_the_bone_its_piece_wraps_is_reseated():
    """The NumPy twin on a sampled finger's stalled lateral band
    (tests/data/sampled_lateral_band_stall.json): its bridge point lies on the
    proximal phalanx, which its first piece wraps, and its second piece's
    straight part leaves it into that bone.  Re-seated where that part leaves
    the bone, the path converges from the stalled point and from its chord to
    the independent polyline oracle's length (before: 38.291 mm from the
    stall, every iteration restructured; 38.166 mm, |∇L| = 0.32 and a cut
    bone from the chord)."""
    import json
    from pathlib import Path
    from ti_tendon import oracle
    fix = json.loads((Path(__file__).parent / "data" / "sampled_lateral_band_stall.json").read_text())
    nodes = {k: np.array(v) for k, v in fix["nodes"].items()}
    caps = [(nodes[a], nodes[z], r) for a, z, r in fix["bones"]]
    _, start, end = fix["string"]
    ref = oracle.shortest_path(nodes[start], nodes[end], caps, n_points=31, max_levels=4)
    for bridges in (fix["bridges"], ()):
        length, pieces, points, g, _ = paths.string_path(nodes[start], nodes[end], caps, bridges)
        assert g < 1e-8
        assert [p[3] for p in pieces] == [1, 2]   # the proximal phalanx, then the middle one
        assert abs(length - ref["length"]) <= 3 * ref["error"] + 1e-6
        for j, pc in enumerate(pieces):   # no straight part through a bone
            chain = [nodes[start]] + list(points) + [nodes[end]]
            assert paths._piece_cut(pc, chain[j], chain[j + 1], caps, set(), set())[0] < 0


def test_a_crease_circle_lies_on_both_bones():
    """`paths.crease_circles`: for two capsules sharing an end node (radii R > r),
    every point of the crease circle is on both surfaces — r from the smaller
    one's axis and R from the shared node — by `physics.capsule_surface_point`
    (which knows nothing of creases); a point turned along it stays on both,
    and equal radii give no crease."""
    J = np.array([0.0, 0.0, 0.0])
    big = (np.array([-60.0, 0.0, 0.0]), J, 10.0)
    small = (J, np.array([35.0, 0.0, -6.0]), 8.0)
    (row,) = paths.crease_circles([big, small])
    assert row[:2] == (0, 1)
    rng = np.random.default_rng(3)
    for p in rng.normal(size=(20, 3)) * 10.0:
        X = paths.crease_project(p, row)
        for Y in (X, paths.crease_turn(X, row, 2.7)):
            assert physics.capsule_surface_point(Y, *big[:2], 10.0)[2] == pytest.approx(10.0, abs=1e-12)
            assert physics.capsule_surface_point(Y, *small[:2], 8.0)[2] == pytest.approx(8.0, abs=1e-12)
        # the turn is ds along the circle: chord 2 r sin(ds / 2r)
        Y = paths.crease_turn(X, row, 2.7)
        assert np.linalg.norm(Y - X) == pytest.approx(2 * 8.0 * np.sin(2.7 / 16.0), rel=1e-12)
    assert paths.crease_circles([big, (J, small[1], 10.0)]) == []


@pytest.mark.parametrize("fixture", ["sampled_transverse_crease_1", "sampled_transverse_crease_2"])
def test_a_transverse_band_crosses_the_mcp_crease(fixture):
    """The NumPy twin on a sampled finger's transverse band from C1 over an
    extended MCP (tests/data/): stalled with one bridge point on the proximal
    phalanx, blocked by the metacarpal's head (|∇L| 0.08 and 0.10, each
    iteration gaining ~4e-9 mm).  With crease points it reaches the
    independent polyline oracle's length from the stall (tried afresh from the
    chord) and from the chord, no straight part through a bone; the second
    band runs along the groove — two points on the crease."""
    import json
    from pathlib import Path
    from ti_tendon import oracle
    fix = json.loads((Path(__file__).parent / "data" / f"{fixture}.json").read_text())
    nodes = {k: np.array(v) for k, v in fix["nodes"].items()}
    caps = [(nodes[a], nodes[z], r) for a, z, r in fix["bones"]]
    _, start, end = fix["string"]
    ref = oracle.shortest_path(nodes[start], nodes[end], caps, n_points=31, max_levels=4)
    for bridges in (fix["bridges"], ()):
        length, pieces, points, g, creases = paths.string_path(nodes[start], nodes[end], caps,
                                                              bridges)
        assert g < 1e-6
        assert abs(length - ref["length"]) <= 3 * ref["error"] + 1e-6
        chain = [nodes[start]] + list(points) + [nodes[end]]
        for j, pc in enumerate(pieces):
            assert paths._piece_cut(pc, chain[j], chain[j + 1], caps, set(), set())[0] < 0
        if fixture.endswith("2"):
            assert creases == [0, 0]


def test_a_wrap_on_an_end_sphere_alone_holds_no_sense():
    """A sampled finger's central band from C1 on the metacarpal's head
    (tests/data/sampled_central_band_sphere_side.json): at one sweep its chord
    dips into the head's sphere (a sphere wrap, as long as the chord to 1e-9
    mm), at the next it misses.  A sphere wrap has no sense of rotation to
    hold; held to the one its cross product gave, the next sweep's piece went
    round the cylinder and across the rim (39.11 mm for a 25.36 mm chord) —
    once every ~150 sweeps, a limit cycle of 0.5–16 N.  With no sense held the
    next piece is the chord."""
    import json
    from pathlib import Path
    fix = json.loads((Path(__file__).parent / "data"
                      / "sampled_central_band_sphere_side.json").read_text())
    first, second = fix["sweeps"]
    caps = [(np.array(a), np.array(b), r) for a, b, r in first["capsules"]]
    p, q = np.array(first["start"]), np.array(first["end"])
    pc = paths.string_piece(p, q, caps)
    assert pc[3] == 0 and pc[0] == pytest.approx(np.linalg.norm(q - p), abs=1e-9)
    side = paths.piece_side(p, pc, caps)
    assert side == 0
    caps = [(np.array(a), np.array(b), r) for a, b, r in second["capsules"]]
    p, q = np.array(second["start"]), np.array(second["end"])
    held = paths.string_piece(p, q, caps, stick=(0, side))
    assert held[0] == pytest.approx(np.linalg.norm(q - p), abs=1e-9)
    # (held to either sense the same piece goes round the cylinder: what the cycle did)
    assert paths.string_piece(p, q, caps, stick=(0, -1))[0] > np.linalg.norm(q - p) + 10.0

"""Estimation–exploration (paper §II-E, Fig. 11): test choice, restart,
objective error, staged evaluation, reproducibility, resume and the
``explore`` command.

Runs are tiny (populations of 6–8, stagnation of 2–3 generations, a few dozen
candidates and held-out tests) so the file stays around a minute.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from ti_tendon import cli
from ti_tendon.inference import build_lattice, load_target, target_from_model
from ti_tendon.inference.eea import (ARMS, EEAConfig, EEARun, Heldout, Observation,
                                     choose_test, disagreement,
                                     evaluate_population, gaussian_crossover, generation,
                                     make_heldout, objective_error, objective_from, observe, pair_errors, Solved,
                                     pick_candidate,
                                     restart, solve_pairs, stage_bounds, tangent_response)
from ti_tendon.studies import eea as study

from conftest import EEA_TINY

TINY = EEA_TINY


@pytest.fixture(scope="module")
def lat(winslow):
    return build_lattice(winslow)


@pytest.fixture(scope="module")
def lattice_target():
    """A hidden network that *is* a 5 x 5 lattice (so a model can match it
    exactly): the middle of the top row grounded, inputs at the bottom corners and middle, every
    link prestressed (0.99 of its span, ~1 N) except two slack ones on the
    bottom row.  Returns (target, its lattice, the target's rest lengths)."""
    from ti_tendon import ModelBuilder
    from ti_tendon.inference import grid_links

    b = ModelBuilder("prestressed lattice")
    for r in range(5):
        for c in range(5):
            b.add_node(f"r{r}c{c}", [25.0 * c, 25.0 * r, 0.0], fixed=r > 0 and c in (0, 4) or r == 4)
    links, names = grid_links(5)
    span = np.array([25.0 * np.hypot(*(np.subtract(q, p))) for p, q in links])
    rest = 0.99 * span
    rest[[0, 1]] = 1.3 * span[[0, 1]]           # h_r0c0, h_r0c1: slack
    for (p, q), name, L0 in zip(links, names, rest):
        b.add_string(name, f"r{p[0]}c{p[1]}", f"r{q[0]}c{q[1]}", modulus=1000.0, area=0.1,
                     rest_length=float(L0))
    m = b.finalize()
    m.extras["inference"] = {"inputs": ["r0c0", "r0c2", "r0c4"],
                             "grounded": [f"r{r}c{c}" for r in range(1, 5) for c in range(5)
                                          if c in (0, 4) or r == 4], "tests": "random",
                             "random": {"magnitude": [0.1, 0.3], "angle": [250.0, 290.0]}}
    target = target_from_model(m, name="lattice-target")
    lattice = build_lattice(target)
    np.testing.assert_allclose(lattice.span, span)
    return target, lattice, rest


# ---- the pieces ----------------------------------------------------------------------
def test_defaults_are_the_papers():
    c = EEAConfig()
    assert (c.population, c.n_populations, c.crossover_rate, c.mutation_rate) == (60, 2, 0.95, 0.05)
    assert (c.stagnation, c.candidates, c.heldout) == (150, 2000, 100)
    ex = cli.build_parser().parse_args(["explore", "winslow"])
    assert (ex.runs, ex.tests) == (study.DEFAULT_RUNS, study.DEFAULT_TESTS) == (10, 20)
    with pytest.raises(ValueError):
        EEAConfig(population=7)


def test_gaussian_crossover(lat):
    rng = np.random.default_rng(0)
    a = np.tile(lat.span * 1.0, (500, 1))
    b = np.tile(lat.span * 1.1, (500, 1))
    ca, cb = gaussian_crossover(rng, a, b, lat, sigma=0.5, clamp=(0.9, 1.5))
    w = (ca - a) / (b - a)                     # the weights, per link
    assert abs(w.mean()) < 0.01 and w.std() == pytest.approx(0.5, rel=0.03)
    assert np.all(ca >= 0.9 * lat.span - 1e-12) and np.all(cb <= 1.5 * lat.span + 1e-12)
    same, _ = gaussian_crossover(rng, a[:3], a[:3], lat, EEAConfig())   # identical parents: a copy
    np.testing.assert_array_equal(same, a[:3])
    assert stage_bounds(1) == [(0, 1)]
    assert stage_bounds(10) == [(0, 1), (1, 3), (3, 7), (7, 10)]


def test_disagreement_formula_and_ranking():
    # two candidates; reactions (C, G=1, 3), displacements (C, I=1, 3); scales 2 N, 0.5 mm
    ra = np.array([[[2.0, 0, 0]], [[2.0, 0, 0]]])
    ua = np.array([[[0.5, 0, 0]], [[0.5, 0, 0]]])
    rb = np.array([[[2.0, 0, 0]], [[0.0, 2.0, 0]]])
    ub = np.array([[[0.5, 0, 0]], [[0.5, 0, 0]]])
    d = disagreement((ra, ua), (rb, ub), (2.0, 0.5), measure="relative")
    # candidate 0: identical → 0; candidate 1: d_A = (1,0,0 | 1,0,0), d_B = (0,1,0 | 1,0,0)
    # ‖d_A − d_B‖ = √2, ½(‖d_A‖ + ‖d_B‖) = √2 → 1
    np.testing.assert_allclose(d, [0.0, 1.0], atol=1e-12)
    # the default, "scaled": ‖d_A − d_B‖ alone = √2
    np.testing.assert_allclose(disagreement((ra, ua), (rb, ub), (2.0, 0.5)), [0.0, np.sqrt(2)],
                               atol=1e-12)
    with pytest.raises(ValueError):
        disagreement((ra, ua), (rb, ub), (2.0, 0.5), measure="loudest")


def test_choice_picks_the_most_disagreeing_candidate(lat):
    """Two lattices that differ only in the links of the left input (slack in
    B); four candidates load one input each or all lightly.  The chosen test is
    the argmax of the disagreements of separately solved predictions, clearly
    ahead of the others."""
    a = lat.span.copy()
    b = a.copy()
    left = lat.input_index[0]
    b[[k for k, (i, j) in enumerate(lat.link_nodes) if left in (i, j)]] *= 1.05
    down = np.array([0.0, -1.0, 0.0])
    cand = np.zeros((4, 3, 3))
    cand[0, 1] = cand[1, 2] = cand[2, 0] = 0.8 * down     # one input each
    cand[3] = 0.3 * down                                   # all three, lightly
    scales = (1.0, 0.1)
    ch = choose_test(lat, [a, b], cand, scales, max_iter=20000, tol=1e-7, measure="relative")
    assert ch.converged.all()
    x0 = lat.model.positions[lat.input_index][None]
    dis = []
    for c in cand:                             # the oracle: one network per solve
        pa = solve_pairs(lat, a[None], c[None], max_iter=20000, tol=1e-9)
        pb = solve_pairs(lat, b[None], c[None], max_iter=20000, tol=1e-9)
        dis.append(disagreement((pa.reaction, pa.location - x0), (pb.reaction, pb.location - x0),
                                scales, measure="relative")[0])
    dis = np.array(dis)
    assert ch.index == int(np.argmax(dis))
    np.testing.assert_array_equal(ch.test, cand[ch.index])
    np.testing.assert_allclose(ch.disagreement, dis, rtol=1e-3, atol=1e-6)
    assert np.sort(dis)[-1] > 3 * np.sort(dis)[-2]          # a clear winner
    # candidates where a model did not converge rank below all converged ones
    assert pick_candidate(np.array([0.1, 5.0, 0.3]), np.array([True, False, True])) == 2
    assert pick_candidate(np.array([0.1, 5.0]), np.array([False, False])) == 1


def test_tangent_prediction_and_linear_choice(lattice_target):
    """On a prestressed lattice (no link changes state under the tests) the
    tangent prediction is exact to first order — its error, relative to the
    response's change, shrinks in proportion to the load change — and the
    linear-mode choice
    (prediction, then exact solves of the most promising few) equals the
    exact one."""
    target, lat, a = lattice_target
    b = a.copy()
    b[[k for k, (i, j) in enumerate(lat.link_nodes) if lat.input_index[2] in (i, j)]] *= 1.003
    down = np.array([0.0, -1.0, 0.0])
    f0 = np.array([0.2, 0.25, 0.15])[:, None] * down
    anchors = []
    for g in (a, b):
        pr = solve_pairs(lat, g[None], f0[None], max_iter=50000, tol=1e-11)
        assert pr.converged.all()
        anchors.append((f0[None], pr.positions, pr.reaction))
    step = np.random.default_rng(8).normal(size=(3, 3)) * [1.0, 1.0, 0.0]
    rel = []
    for h in (0.002, 0.0002):        # small enough that no link changes state
        q = (f0 + h * step)[None]
        r_lin, x_lin = tangent_response(lat, a, anchors[0][1], anchors[0][2], f0[None], q, [0])
        ex = solve_pairs(lat, a[None], q, max_iter=50000, tol=1e-12)
        dr = np.linalg.norm(ex.reaction - anchors[0][2])
        dx = np.linalg.norm(ex.location - anchors[0][1][:, lat.input_index])
        rel.append((np.linalg.norm(r_lin - ex.reaction) / dr,
                    np.linalg.norm(x_lin[:, lat.input_index] - ex.location) / dx))
    # the prediction error is a small fraction of the change, and that fraction ∝ h
    assert max(rel[0]) < 0.02
    assert rel[1][0] < 0.2 * rel[0][0] and rel[1][1] < 0.2 * rel[0][1]
    rng = np.random.default_rng(3)
    cand = f0[None] * rng.uniform(0.7, 1.3, (24, 3, 1))
    scales = (1.0, 0.1)
    full = choose_test(lat, [a, b], cand, scales, anchors=anchors, max_iter=50000, tol=1e-9)
    for warm in ("nearest", "linear"):
        lin = choose_test(lat, [a, b], cand, scales, anchors=anchors, mode="linear", verify=4,
                          warm=warm, max_iter=50000, tol=1e-9)
        assert lin.index == full.index
        assert lin.converged.sum() == 4          # only the verified candidates were solved
        np.testing.assert_allclose(lin.disagreement[lin.index], full.disagreement[full.index],
                                   rtol=1e-5)


def test_fitness_error_by_hand():
    """ε_p = ‖d' − d‖ / ‖d‖, d = (reactions / s_F, w · displacements / s_u) with
    the first test's norms as scales, plus the residual penalty."""
    obs = Observation(reaction=np.array([[[3.0, 4.0, 0]], [[0.0, 10.0, 0]]]),
                      location=np.array([[[0.0, -2.0, 0]], [[0.0, -1.0, 0]]]),
                      displacement=np.array([[[0.0, -2.0, 0]], [[0.0, -1.0, 0]]]))
    assert obs.fitness_scales() == (5.0, 2.0)
    pairs = Solved(reaction=np.array([[[3.0, 4.0, 0]], [[0.0, 10.0, 0]], [[0.0, 10.0, 0]]]),
                   location=np.array([[[0.0, -2.0, 0]], [[0.0, -2.0, 0]], [[0.0, -1.0, 0]]]),
                   positions=np.zeros((3, 1, 3)), converged=np.array([True, True, False]),
                   residual=np.array([0.0, 0.0, 0.5]), iterations=np.zeros(3, int),
                   peak=np.array([1.0, 1.0, 2.0]))
    x0 = np.zeros((1, 3))
    eps = pair_errors(pairs, obs, [0, 1, 1], 1.0, x0)
    # test 2: d = (0, 2 | 0, −0.5); pair 2 predicts u = −2: Δd = 0.5 → 0.5 / √4.25
    # pair 3 is exact but stopped at 0.5 N residual under a 2 N test: + 0.25
    np.testing.assert_allclose(eps, [0.0, 0.5 / np.sqrt(4.25), 0.25], atol=1e-12)
    np.testing.assert_allclose(pair_errors(pairs, obs, [0, 1, 1], 0.0, x0), [0, 0, 0.25],
                               atol=1e-12)          # reactions only


def test_objective_error_by_hand():
    obs = Observation(reaction=np.array([[[3.0, 4.0, 0]], [[0.0, 2.0, 0]]]),
                      location=np.zeros((2, 1, 3)),
                      displacement=np.array([[[0.0, -1.0, 0]], [[0.0, -1.0, 0]]]))
    held = Heldout(np.zeros((2, 1, 3)), obs)
    # s_F = RMS(|F|) = √((25 + 4)/2), s_u = 1
    sF = np.sqrt(14.5)
    pred_r = np.array([[[3.0, 4.0, 0]], [[0.0, 3.0, 0]]])      # test 2: 1 N off
    pred_u = np.array([[[0.0, -1.0, 0]], [[0.0, -1.5, 0]]])    # test 2: 0.5 mm off
    per = objective_from(pred_r, pred_u, held)
    want2 = np.hypot(1 / sF, 0.5) / np.hypot(2 / sF, 1.0)
    np.testing.assert_allclose(per, [0.0, want2], atol=1e-12)


def test_objective_error_on_a_known_pair(lattice_target):
    target, lat, rest = lattice_target
    held = make_heldout(target, seed=3, n=10)
    exact = objective_error(lat, rest, held)
    assert exact["error"] < 1e-4 and exact["converged"] == 10
    other = rest.copy()
    other[20] = 1.3 * lat.span[20]             # v_r0c0 slack: the left input hangs diagonally
    e = objective_error(lat, other, held)
    # the same number from separate solves and the formula by hand
    x0 = lat.model.positions[lat.input_index][None]
    pr = solve_pairs(lat, np.repeat(other[None], 10, 0), held.tests, max_iter=20000, tol=1e-9)
    sF = np.sqrt(np.mean(np.sum(held.obs.reaction.reshape(10, -1) ** 2, axis=1)))
    su = np.sqrt(np.mean(np.sum(held.obs.displacement.reshape(10, -1) ** 2, axis=1)))
    dm = np.concatenate([pr.reaction.reshape(10, -1) / sF,
                         (pr.location - x0).reshape(10, -1) / su], axis=1)
    dt = np.concatenate([held.obs.reaction.reshape(10, -1) / sF,
                         held.obs.displacement.reshape(10, -1) / su], axis=1)
    want = (np.linalg.norm(dm - dt, axis=1) / np.linalg.norm(dt, axis=1)).max()
    assert e["error"] > 1e-3
    assert e["error"] == pytest.approx(want, rel=1e-4)


def test_restart_keeps_the_best(winslow, lat):
    cfg = EEAConfig(**{**TINY, "max_iter": 20000, "tol": 1e-7})   # solves to equilibrium
    rng = np.random.default_rng(5)
    tests = winslow.random_tests(rng, 3)
    obs = observe(winslow, tests)
    two = Observation(*(a[:2] for a in obs.arrays()))
    pop, _ = evaluate_population(lat, rng.uniform(0.97, 1.15, (6, lat.n_links)) * lat.span,
                                 tests[:2], two, cfg)
    best_rest, best_fit = pop.best()
    i = pop.best_index()
    new, solved = restart(rng, lat, pop, tests, obs, cfg)
    assert new.rest.shape == (6, lat.n_links) and new.eps.shape == (6, 3)
    np.testing.assert_array_equal(new.rest[0], best_rest)
    np.testing.assert_array_equal(new.eps[0, :2], pop.eps[i])        # its data kept ...
    assert np.isfinite(new.eps[0, 2])                                 # ... and the new test's
    assert not np.any(np.all(new.rest[1:] == best_rest, axis=1))      # the rest are new
    assert solved == 1 + 5 * 3
    # the kept model's new-test data equal a fresh evaluation of it on all tests
    full, _ = evaluate_population(lat, best_rest[None], tests, obs, cfg)
    np.testing.assert_allclose(new.eps[0], full.eps[0], rtol=1e-3, atol=1e-4)


def test_staged_evaluation_selects_exactly_like_full(winslow, lat):
    """Early rejection changes what is solved, never who survives."""
    rng = np.random.default_rng(2)
    tests = winslow.random_tests(rng, 4)
    obs = observe(winslow, tests)
    outs = []
    for staged in (True, False):
        cfg = EEAConfig(**{**TINY, "staged": staged, "stagnation": 50})
        r = np.random.default_rng(11)
        pops = [evaluate_population(lat, r.uniform(0.97, 1.15, (6, lat.n_links)) * lat.span,
                                    tests, obs, cfg)[0] for _ in range(2)]
        solved = sum(generation(r, lat, pops, tests, obs, cfg) for _ in range(3))
        outs.append((pops, solved))
    (ps, ns), (pf, nf) = outs
    for a, b in zip(ps, pf):
        np.testing.assert_array_equal(a.rest, b.rest)
        np.testing.assert_array_equal(a.eps, b.eps)
    assert ns <= nf


# ---- runs ---------------------------------------------------------------------------
def _run_records(target, lat, arm, n, cfg, seed=7, k=0):
    held = make_heldout(target, seed, cfg.heldout)
    run = EEARun.start(target, lat, cfg, arm, seed, k, held)
    for _ in range(n):
        run.cycle()
    return run


def test_a_run_chooses_tests_and_records_errors(winslow, lat):
    cfg = EEAConfig(**TINY, candidate_audit=True)
    run = _run_records(winslow, lat, "disagreement", 2, cfg)
    assert run.n_tests == 2 and len(run.errors) == 2
    r2 = run.records[1]
    assert r2["how"] == "disagreement" and 0 <= r2["candidate_index"] < cfg.candidates
    assert r2["disagreement"] >= r2["disagreement_median"]
    audit = r2["audit"]                          # the linear-mode pick against all solved
    assert audit["chosen_exact"] <= audit["exact_max"] * (1 + 1e-9)
    assert audit["chosen_rank"] < cfg.candidates
    assert all(np.isfinite(run.errors))
    assert all(g >= cfg.stagnation for g in r2["generations"])
    # tests stay within the declared ranges: along the tendons, magnitudes in range
    mags = np.linalg.norm(run.tests, axis=2)
    lo, hi = winslow.random["magnitude"]
    assert np.all((mags >= lo - 1e-12) & (mags <= hi + 1e-12))


def test_study_is_reproducible_by_seed_and_across_processes(tmp_path):
    cfg = EEAConfig(**TINY)
    kw = dict(runs=1, n_tests=2, config=cfg, progress=False, figures=False)
    s1 = study.run("winslow", seed=4, workers=1, out=tmp_path / "a", **kw)
    s2 = study.run("winslow", seed=4, workers=2, out=tmp_path / "b", **kw)   # two processes
    s3 = study.run("winslow", seed=5, workers=1, out=tmp_path / "c", **kw)
    for arm in ARMS:
        assert s1["arms"][arm]["error"] == s2["arms"][arm]["error"]
        assert s1["arms"][arm]["tests"] == s2["arms"][arm]["tests"]
    assert s1["arms"]["random"]["tests"] != s3["arms"]["random"]["tests"]
    # paired arms: the same first test and first error; the second tests differ
    ti, tr = s1["arms"]["disagreement"]["tests"][0], s1["arms"]["random"]["tests"][0]
    assert ti[0] == tr[0] and ti[1] != tr[1]
    assert s1["arms"]["disagreement"]["error"][0][0] == s1["arms"]["random"]["error"][0][0]
    disk = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert set(disk) >= {"target", "runs", "arms", "p_values"}
    assert disk["target"] == "winslow" and disk["runs"] == 1
    assert len(disk["p_values"]) == 2 and disk["finished"]
    # a resumed study counts the wall time of the legs before it, and says how each ran
    disk["wall_seconds"] += 1000.0
    (tmp_path / "a" / "summary.json").write_text(json.dumps(disk))
    again = study.run("winslow", seed=4, workers=2, out=tmp_path / "a", resume=True, **kw)
    assert again["wall_seconds"] >= disk["wall_seconds"]
    assert again["ran_on"] == "1 worker(s), then 2 worker(s)"
    assert again["arms"] == s1["arms"]


def test_resume_equals_uninterrupted(tmp_path, winslow, monkeypatch):
    import ti_tendon.inference.eea as eea_mod

    cfg = EEAConfig(**TINY)
    spec = {"target": winslow.source, "arm": "intelligent", "run": 0, "seed": 9, "tests": 3,
            "config": cfg.to_dict(), "out": str(tmp_path / "full"), "resume": False}
    full = study.run_one(spec, winslow, report=lambda m: None)

    class Stop(Exception):
        pass

    real = eea_mod.generation

    def interrupted(rng, lattice, pops, tests, *a, **k):
        if len(tests) == 3:                    # while evolving on the third test
            raise Stop
        return real(rng, lattice, pops, tests, *a, **k)

    cut = {**spec, "out": str(tmp_path / "cut")}
    monkeypatch.setattr(eea_mod, "generation", interrupted)
    with pytest.raises(Stop):
        study.run_one(cut, winslow, report=lambda m: None)
    monkeypatch.setattr(eea_mod, "generation", real)
    saved = json.loads((tmp_path / "cut" / "runs" / "intelligent_00.json").read_text())
    assert len(saved["records"]) == 2
    resumed = study.run_one({**cut, "resume": True}, winslow, report=lambda m: None)
    strip = lambda recs: [{k: v for k, v in r.items() if k not in ("seconds", "choice_seconds",
                                                                   "diagnosis_seconds")}
                          for r in recs]
    assert strip(resumed) == strip(full)
    # a checkpoint of another study is refused
    with pytest.raises(study.StudyError):
        study.run_one({**cut, "resume": True, "seed": 10}, winslow, report=lambda m: None)


def test_cli_explore(tmp_path, capsys, monkeypatch):
    assert cli.main(["explore", "no-such-target"]) == 2
    assert "no such target" in capsys.readouterr().err
    text = (load_target("a").source and open(load_target("a").source).read())
    no_random = tmp_path / "a_sys.toml"
    no_random.write_text(text.replace("random = {", "# random = {"))
    assert cli.main(["explore", str(no_random)]) == 2
    assert "random" in capsys.readouterr().err
    monkeypatch.setattr(study, "default_config", lambda preset="ours": EEAConfig(**TINY))
    out = tmp_path / "ex"
    assert cli.main(["explore", "winslow", "--runs", "1", "--tests", "1", "--workers", "1",
                     "--out", str(out)]) == 0
    assert (out / "summary.json").exists() and (out / "fig11_error.png").exists()
    assert (out / "runs" / "disagreement_00.npz").exists()
    assert "objective error" in capsys.readouterr().err


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_no_worker_outlives_the_study(tmp_path, sig):
    """Stopping ``explore`` (SIGTERM: the pool is shut down; SIGKILL: the workers
    notice their parent is gone) leaves no worker computing."""
    import signal
    import subprocess
    import sys
    import time

    if not os.path.isdir("/proc"):
        pytest.skip("needs /proc")
    code = ("import sys; from ti_tendon.studies import eea; from ti_tendon import cli;"
            "from ti_tendon.inference.eea import EEAConfig;"
            "eea.default_config = lambda preset='ours': EEAConfig(population=6, stagnation=10**6,"
            " max_generations=10**6, candidates=40, heldout=12);"
            f"sys.exit(cli.main(['explore', 'winslow', '--runs', '2', '--tests', '3',"
            f" '--workers', '2', '--out', {str(tmp_path / 'out')!r}]))")
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, text=True)
    try:
        deadline = time.time() + 60
        workers = []
        while time.time() < deadline and len(workers) < 2:   # spawn: a resource tracker too
            time.sleep(0.5)
            workers = [p for p in _children(proc.pid)
                       if "spawn_main" in open(f"/proc/{p}/cmdline").read()]
        assert len(workers) == 2, "the workers did not start"
        time.sleep(3)                                        # let them compute
        proc.send_signal(getattr(signal, sig))
        proc.wait(timeout=30)
        deadline = time.time() + 15
        while time.time() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.5)
        assert not any(_alive(p) for p in workers), "a worker outlived the study"
        if sig == "SIGTERM":
            assert proc.returncode == 130
            assert "interrupted" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()


def test_summary_statistics_by_hand():
    from scipy import stats

    intel = [[1.0, 0.30], [1.0, 0.40], [1.0, 0.35]]
    rand = [[1.0, 0.60], [1.0, 0.50], [1.0, 0.70], [1.0, 0.65]]
    s = study.summarize({"intelligent": intel, "random": rand}, 2)
    a, b = np.array([0.30, 0.40, 0.35]), np.array([0.60, 0.50, 0.70, 0.65])
    va, vb = a.var(ddof=1) / 3, b.var(ddof=1) / 4
    t = (a.mean() - b.mean()) / np.sqrt(va + vb)
    df = (va + vb) ** 2 / (va ** 2 / 2 + vb ** 2 / 3)
    assert s["p_values"][1] == pytest.approx(stats.t.cdf(t, df), rel=1e-9)   # one-sided, less
    assert s["p_values"][1] < 0.01
    assert s["p_values"][0] is None                   # no spread: undefined, not 0 or 1
    assert s["mean"]["intelligent"][1] == pytest.approx(0.35)
    assert s["se"]["random"][1] == pytest.approx(np.sqrt(vb))
    assert s["se_separated"] == [False, True]
    # the other direction is not significant
    flip = study.summarize({"intelligent": rand, "random": intel}, 2)
    assert flip["p_values"][1] > 0.99 and flip["se_separated"][1] is False

"""The evolutionary core (issue 12): it reproduces the selection decisions of the
two engines it replaced, the disagreement measure, the paper's test space,
refinement by Levenberg–Marquardt, the identifiability check, the shared first
cycle and a study run through a Dask cluster.

The references below are the v1 implementations of one planar-GA generation
(``PlanarGA.step``) and one estimation–exploration generation
(``eea.generation``), copied from commit a1415a0 with only their data
structures reduced to dicts of arrays; they use the public full-evaluation
solves (`fitness.evaluate`, `core.solve_pairs`) and the operators, whose own
behaviour tests in test_ga.py / test_eea.py check.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ti_tendon import cli
from ti_tendon.errors import StudyError
from ti_tendon.inference import build_lattice, load_target, target_from_model
from ti_tendon.inference.config import EEAConfig, GAConfig
from ti_tendon.inference.core import (ReactionObjective, fitness_from_errors, solve_pairs,
                                      stage_bounds, total_error)
from ti_tendon.inference.eea import (choose_test, disagreement, evaluate_population,
                                     generation, observe, pair_errors,
                                     spread_of_tests)
from ti_tendon.inference.fitness import evaluate
from ti_tendon.inference.ga import PlanarGA
from ti_tendon.inference.identify import check_identifiable
from ti_tendon.inference.operators import (crossover, crowding_pairing, crowding_replace,
                                           gaussian_crossover, genome_distance,
                                           init_population, mutate)
from ti_tendon.inference.refine import refine

from conftest import EEA_TINY

GA_TINY = dict(population=8, stagnation=3, max_generations=6, max_iter=300, tol=1e-4)


# ---- v1 reference implementations ------------------------------------------------
def v1_ga_step(rng, lat, c, pop, ev, tests, observed):
    """v1 ``PlanarGA.step``: returns (population, evaluation arrays) after one
    generation (every child evaluated on every test in one solve)."""
    P = pop.shape[0]
    order = rng.permutation(P)
    pa, pb = order[0::2], order[1::2]
    ca, cb = pop[pa].copy(), pop[pb].copy()
    do_x = rng.random(P // 2) < c.crossover_rate
    for k in np.nonzero(do_x)[0]:
        ca[k], cb[k], _ = crossover(rng, pop[pa[k]], pop[pb[k]], lat)
    kids = mutate(rng, np.concatenate([ca, cb]), lat, links=c.mutation_links,
                  sigma=c.mutation_sigma, clamp=c.clamp)
    parents = np.concatenate([pa, pb])
    new = evaluate(lat, kids, tests, observed, ev["positions"][parents], max_iter=c.max_iter,
                   tol=c.tol, method=c.method)
    h = P // 2
    ka, kb = kids[:h], kids[h:]
    A, B = pop[pa], pop[pb]
    d = lambda x, y: genome_distance(x, y, lat)
    straight = crowding_pairing(d(A, ka), d(B, kb), d(A, kb), d(B, ka))
    rival_a = np.where(straight, np.arange(h), np.arange(h) + h)
    rival_b = np.where(straight, np.arange(h) + h, np.arange(h))
    par = np.concatenate([pa, pb])
    kid = np.concatenate([rival_a, rival_b])
    win = crowding_replace(fitness_from_errors(ev["eps"])[par], new.fitness[kid])
    for name in ("eps", "positions", "reaction", "tension"):
        ev[name][par[win]] = getattr(new, name)[kid[win]]
    pop = pop.copy()
    pop[par[win]] = kids[kid[win]]
    return pop, ev


def v1_eea_generation(rng, lat, pops, tests, obs, config):
    """v1 ``eea.generation`` (staged) on populations given as dicts."""
    T = len(tests)
    x0 = lat.model.positions[lat.input_index]
    jobs = []
    for p in pops:
        P = p["rest"].shape[0]
        h = P // 2
        order = rng.permutation(P)
        pa, pb = order[0::2], order[1::2]
        A, B = p["rest"][pa], p["rest"][pb]
        do_x = rng.random(h) < config.crossover_rate
        xa, xb = gaussian_crossover(rng, A, B, lat, sigma=config.crossover_sigma,
                                    clamp=config.clamp)
        kids = np.concatenate([np.where(do_x[:, None], xa, A), np.where(do_x[:, None], xb, B)])
        do_m = rng.random(P) < config.mutation_rate
        mutated = mutate(rng, kids, lat, links=config.mutation_links,
                         sigma=config.mutation_sigma, clamp=config.clamp)
        kids = np.where(do_m[:, None], mutated, kids)
        base = np.concatenate([pa, pb])
        changed = np.any(kids != p["rest"][base], axis=1)
        d = lambda x, y: genome_distance(x, y, lat)
        straight = crowding_pairing(d(A, kids[:h]), d(B, kids[h:]), d(A, kids[h:]),
                                    d(B, kids[:h]))
        rival = np.concatenate([np.where(straight, pa, pb), np.where(straight, pb, pa)])
        jobs.append((kids, base, rival, changed))
    slots = np.concatenate([np.full(int(j[3].sum()), k) for k, j in enumerate(jobs)])
    childs = np.concatenate([np.nonzero(j[3])[0] for j in jobs])
    K = len(childs)
    rival_eps = np.array([total_error(pops[j]["eps"][jobs[j][2][c]])
                          for j, c in zip(slots, childs)])
    order = np.array([np.argsort(-pops[j]["eps"][jobs[j][2][c]], kind="stable")
                      for j, c in zip(slots, childs)]).reshape(K, T)
    eps = np.full((K, T), np.nan)
    positions = np.zeros((K, T, lat.n_nodes, 3))
    alive = np.ones(K, bool)
    for lo, hi in stage_bounds(T):
        ci = np.nonzero(alive)[0]
        if len(ci) == 0:
            break
        cc = np.repeat(ci, hi - lo)
        tt = order[ci, lo:hi].reshape(-1)
        rest = np.array([jobs[slots[c]][0][childs[c]] for c in cc])
        start = np.array([pops[slots[c]]["positions"][jobs[slots[c]][1][childs[c]], t]
                          for c, t in zip(cc, tt)])
        pr = solve_pairs(lat, rest, tests[tt], start, max_iter=config.max_iter, tol=config.tol)
        eps[cc, tt] = pair_errors(pr, obs, tt, config.location_weight, x0)
        positions[cc, tt] = pr.positions
        if hi < T:
            done_e = np.where(np.isnan(eps[ci]), 0.0, eps[ci])
            bound = 0.5 * done_e.max(axis=1) + 0.5 * done_e.sum(axis=1) / T
            alive[ci[bound > rival_eps[ci] * (1 + 1e-12) + 1e-15]] = False
    for j, p in enumerate(pops):
        kids, base, rival, changed = jobs[j]
        mine = np.nonzero((slots == j) & alive)[0]
        r = rival[childs[mine]]
        win = crowding_replace(fitness_from_errors(p["eps"])[r], fitness_from_errors(eps[mine]))
        w, rw = mine[win], r[win]
        p["rest"][rw] = kids[childs[w]]
        p["eps"][rw] = eps[w]
        p["positions"][rw] = positions[w]


def test_core_reproduces_the_v1_planar_ga(target_a):
    """Five generations on two tests, seed 3: the same survivors, bit for bit."""
    lat = build_lattice(target_a)
    cfg = GAConfig(**GA_TINY)
    tests = target_a.systematic_tests()[[0, 4]]
    observed = target_a.observe(tests)
    ga = PlanarGA.start(lat, cfg, np.random.default_rng(3))
    ref_rng = np.random.default_rng(3)
    ref_pop = init_population(ref_rng, lat, cfg.population, init_range=cfg.init_range)
    for k in range(2):
        ga.add_test(tests[k], observed[k])
    start = None
    ev0 = evaluate(lat, ref_pop, tests[:1], observed[:1], max_iter=cfg.max_iter, tol=cfg.tol)
    ev1 = evaluate(lat, ref_pop, tests[1:], observed[1:], ev0.positions[:, -1:],
                   max_iter=cfg.max_iter, tol=cfg.tol)
    ref = {f: np.concatenate([getattr(ev0, f), getattr(ev1, f)], axis=1)
           for f in ("eps", "positions", "reaction", "tension")}
    del start
    np.testing.assert_array_equal(ga.pop.eps, ref["eps"])
    replaced = 0
    for _ in range(5):
        before = ga.population.copy()
        ga.step()
        ref_pop, ref = v1_ga_step(ref_rng, lat, cfg, ref_pop, ref, tests, observed)
        np.testing.assert_array_equal(ga.population, ref_pop)
        np.testing.assert_array_equal(ga.pop.eps, ref["eps"])
        np.testing.assert_array_equal(ga.pop.positions, ref["positions"])
        replaced += int(np.any(ga.population != before, axis=1).sum())
    assert replaced > 0                                  # selection did something
    # staged evaluation selects exactly like full evaluation, with fewer solves
    staged = PlanarGA.start(lat, GAConfig(**GA_TINY, staged=True), np.random.default_rng(3))
    full = PlanarGA.start(lat, cfg, np.random.default_rng(3))
    for g in (staged, full):
        for k in range(2):
            g.add_test(tests[k], observed[k])
        for _ in range(5):
            g.step()
    np.testing.assert_array_equal(staged.population, full.population)
    np.testing.assert_array_equal(staged.pop.eps, full.pop.eps)
    assert staged.evaluations <= full.evaluations


def test_core_reproduces_the_v1_eea_generation(winslow):
    lat = build_lattice(winslow)
    rng = np.random.default_rng(2)
    tests = winslow.random_tests(rng, 4)
    obs = observe(winslow, tests)
    cfg = EEAConfig(**{**EEA_TINY, "stagnation": 50})
    r0 = np.random.default_rng(11)
    pops = [evaluate_population(lat, r0.uniform(0.97, 1.15, (6, lat.n_links)) * lat.span,
                                tests, obs, cfg)[0] for _ in range(2)]
    ref = [{"rest": p.rest.copy(), "eps": p.eps.copy(), "positions": p.positions.copy()}
           for p in pops]
    ra, rb = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(3):
        generation(ra, lat, pops, tests, obs, cfg)
        v1_eea_generation(rb, lat, ref, tests, obs, cfg)
    for p, q in zip(pops, ref):
        np.testing.assert_array_equal(p.rest, q["rest"])
        np.testing.assert_array_equal(p.eps, q["eps"])
        np.testing.assert_array_equal(p.positions, q["positions"])


# ---- the disagreement measure and the test space ----------------------------------------
def test_scaled_disagreement_prefers_the_informative_heavy_test():
    """Two models agree to 10 % at a light load where both barely respond and to
    10 % at a heavy load (100× the response): in units of the target's typical
    response the heavy test shows 100× the disagreement, while the v1 relative
    measure ranks the two alike and a 20 % light-load difference above both."""
    r = lambda v: np.array(v, float).reshape(-1, 1, 3)
    scales = (1.0, 1.0)
    a = (r([[0.01, 0, 0], [1.0, 0, 0], [0.01, 0, 0]]), r([[0, 0, 0]] * 3))
    b = (r([[0.011, 0, 0], [1.1, 0, 0], [0.012, 0, 0]]), r([[0, 0, 0]] * 3))
    rel = disagreement(a, b, scales, measure="relative")
    sc = disagreement(a, b, scales)
    assert np.argmax(rel) == 2 and np.argmax(sc) == 1
    np.testing.assert_allclose(sc, [0.001, 0.1, 0.002], rtol=1e-12)


def test_choice_picks_the_heavy_test_where_models_differ_only_under_heavy_loads():
    """On a prestressed lattice, model A has the diagonal from the left input up
    to the free node r1c1 slack; model B has it just long enough to tighten
    once the input is pulled down hard.  Under light loads the two are the same
    network; the chosen test is a heavy one, and the light ones show no
    disagreement at all."""
    target, exact = _prestressed_target()
    lat = build_lattice(target)
    e = lat.model.element_names.index("d_r0c0")
    a = exact.copy()
    a[e] = 1.3 * lat.span[e]                              # slack under every test
    mags = np.linspace(0.2, 3.0, 8)
    cand = np.zeros((len(mags), 3, 3))
    cand[:, :, 1] = -mags[:, None]                        # all three inputs pulled down
    sv = solve_pairs(lat, np.repeat(a[None], len(mags), 0), cand, max_iter=100_000, tol=1e-10)
    assert sv.converged.all()
    i, j = lat.link_nodes[e]
    L = np.linalg.norm(sv.positions[:, j] - sv.positions[:, i], axis=1)
    assert L[:4].max() < L[4:].min()                      # heavy loads part its ends more
    b = a.copy()
    b[e] = 0.5 * (L[:4].max() + L[4:].min())              # taut only in the heavier half
    for measure in ("scaled", "relative"):
        ch = choose_test(lat, [a, b], cand, (1.0, 1.0), max_iter=100_000, tol=1e-10,
                         measure=measure)
        assert ch.converged.all()
        assert np.all(ch.disagreement[:4] < 1e-6 * ch.disagreement.max())
        assert ch.index >= 4
    assert ch.index >= 4 and choose_test(lat, [a, b], cand, (1.0, 1.0), max_iter=100_000,
                                         tol=1e-10).index == len(mags) - 1   # the heaviest


def test_vertical_test_space_and_spread(winslow):
    rng1, rng2 = np.random.default_rng(4), np.random.default_rng(4)
    dec = winslow.random_tests(rng1, 50)
    ver = winslow.random_tests(rng2, 50, space="vertical")
    np.testing.assert_allclose(np.linalg.norm(ver, axis=2), np.linalg.norm(dec, axis=2))
    assert np.all(ver[..., 0] == 0) and np.all(ver[..., 1] < 0)    # vertical, downward
    s = spread_of_tests(winslow, dec)
    assert s["n_tests"] == 50 and 0 < s["coverage"] <= 1
    lo, hi = winslow.random["magnitude"]
    u = (np.linalg.norm(dec, axis=2) - lo) / (hi - lo)
    assert s["edge_fraction"] == pytest.approx(((u < 0.1) | (u > 0.9)).mean())
    assert 0.05 < s["edge_fraction"] < 0.4                # uniform draws: about 0.2
    heavy = dec / np.linalg.norm(dec, axis=2, keepdims=True) * hi
    assert spread_of_tests(winslow, heavy)["edge_fraction"] == 1.0
    assert spread_of_tests(winslow, heavy)["coverage"] == 1 / 27
    with pytest.raises(ValueError):
        EEAConfig(test_space="sideways")


# ---- refinement -------------------------------------------------------------------
def _prestressed_target():
    """A hidden network that *is* a 5 x 5 lattice, anchored on three sides so every
    link is prestressed (0.99 of its span); inputs on the bottom row."""
    from ti_tendon import ModelBuilder
    from ti_tendon.inference import grid_links

    b = ModelBuilder("prestressed lattice")
    for r in range(5):
        for c in range(5):
            b.add_node(f"r{r}c{c}", [25.0 * c, 25.0 * r, 0.0],
                       fixed=(r > 0 and c in (0, 4)) or r == 4)
    links, names = grid_links(5)
    span = np.array([25.0 * np.hypot(*(np.subtract(q, p))) for p, q in links])
    rest = 0.99 * span
    for (p, q), name, L0 in zip(links, names, rest):
        b.add_string(name, f"r{p[0]}c{p[1]}", f"r{q[0]}c{q[1]}", modulus=1000.0, area=0.1,
                     rest_length=float(L0))
    m = b.finalize()
    m.extras["inference"] = {"inputs": ["r0c0", "r0c2", "r0c4"],
                             "grounded": [f"r{r}c{c}" for r in range(1, 5) for c in range(5)
                                          if c in (0, 4) or r == 4], "tests": "random",
                             "random": {"magnitude": [0.1, 0.3], "angle": [250.0, 290.0]}}
    return target_from_model(m, name="prestressed"), rest


@pytest.mark.parametrize("which", ["reactions", "stacked"])
def test_refinement_lowers_the_error_of_a_perturbed_known_network(which):
    target, exact = _prestressed_target()
    lat = build_lattice(target)
    rng = np.random.default_rng(1)
    tests = target.random_tests(rng, 3)
    cfg = GAConfig(max_iter=50_000, tol=1e-8)
    if which == "reactions":
        objective = ReactionObjective(target.observe(tests))
    else:
        from ti_tendon.inference.eea import objective_for
        objective = objective_for(observe(target, tests), 1.0,
                                  lat.model.positions[lat.input_index])
    start = exact * (1 + rng.normal(0, 0.003, lat.n_links))       # every link taut still
    sv = solve_pairs(lat, np.repeat(start[None], 3, 0), tests, max_iter=50_000, tol=1e-8)
    assert sv.converged.all()
    pop, rec = refine(lat, start, sv.positions, tests, objective, cfg, iterations=8)
    assert rec["error_before"] > 1e-3
    assert rec["error_after"] < 0.2 * rec["error_before"]
    assert rec["accepted"] >= 1 and rec["solved"] > 3
    assert float(total_error(pop.eps[0])) == pytest.approx(rec["error_after"])
    # the reported error is that of an independent solve of the refined model
    again = solve_pairs(lat, np.repeat(pop.rest, 3, 0), tests, max_iter=50_000, tol=1e-10)
    from ti_tendon.inference.core import pair_errors as core_pair_errors
    assert float(total_error(core_pair_errors(objective, again, np.arange(3)))) == \
        pytest.approx(rec["error_after"], rel=1e-3, abs=1e-6)


# ---- identifiability -----------------------------------------------------------------------
def _single_ground(tmp_path):
    text = open(load_target("a").source).read()
    text = text.replace('grounded = ["foot_l", "foot_r"]', 'grounded = ["foot_l"]')
    # foot_r becomes a free node: find its [[nodes]] entry and drop "fixed = true"
    blocks = text.split("[[nodes]]")
    blocks = [b.replace("fixed = true", "") if 'name = "foot_r"' in b else b for b in blocks]
    p = tmp_path / "one_ground.toml"
    p.write_text("[[nodes]]".join(blocks))
    return p


def test_identifiability_refuses_one_ground_and_accepts_the_bundled(tmp_path, capsys,
                                                                    monkeypatch):
    p = _single_ground(tmp_path)
    target = load_target(p)
    assert target.grounded == ("foot_l",)
    with pytest.raises(StudyError, match="one grounded node"):
        check_identifiable(target)
    check_identifiable(target, locations=True)           # locations do depend on the network
    for name in ("a", "winslow"):
        check_identifiable(load_target(name))
        check_identifiable(load_target(name), locations=True)
    rc = cli.main(["infer", str(p), "--n-tests", "1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--force" in err, err
    assert not (tmp_path / "o").exists()
    # --force runs anyway, and shows why it was refused: any lattice fits perfectly
    from ti_tendon.studies import planar_ga
    monkeypatch.setattr(planar_ga, "GAConfig", lambda **kw: GAConfig(**GA_TINY))
    monkeypatch.setattr(planar_ga, "N_HELDOUT", 10)
    rc = cli.main(["infer", str(p), "--n-tests", "2", "--force", "--out", str(tmp_path / "f")])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert min(s["best_fitness"]) > 0.999 and max(s["heldout_error"]) < 1e-3


def test_identifiability_numerical_check_catches_statics(tmp_path):
    """The numerical check compares very different random lattices: on `a` their
    reactions differ at O(1); with one grounded node (reaction fixed by
    statics) they agree to rounding."""
    from ti_tendon.inference import identify

    target = load_target("a")
    assert identify.data_spread(target, target.systematic_tests(), locations=False) > 1e-3
    # the one-ground data, checked numerically rather than by the rule: spread 0
    one = load_target(_single_ground(tmp_path))
    assert identify.data_spread(one, one.systematic_tests(), locations=False) < 1e-6


# ---- the study: shared first cycle, Dask --------------------------------------------------
def test_first_cycle_is_computed_once(tmp_path, monkeypatch):
    from ti_tendon.studies import eea as study

    calls = []
    real = study.cycle_task

    def counting(spec, state):
        calls.append((spec["arm"], 0 if state is None else len(state[0]["records"])))
        return real(spec, state)

    monkeypatch.setattr(study, "cycle_task", counting)
    s = study.run("winslow", runs=1, n_tests=2, seed=4, workers=1, out=tmp_path / "s",
                  config=EEAConfig(**EEA_TINY), progress=False, figures=False)
    assert sorted(calls) == [("disagreement", 0), ("disagreement", 1), ("random", 1)]
    ti, tr = s["arms"]["disagreement"], s["arms"]["random"]
    assert ti["error"][0][0] == tr["error"][0][0] and ti["tests"][0][0] == tr["tests"][0][0]
    assert ti["tests"][0][1] != tr["tests"][0][1]
    assert ti["test_spread"][0]["n_tests"] == 2


def _ga_comparable(folder):
    s = json.loads((folder / "summary.json").read_text())
    models = sorted(folder.glob("best_after_test_*.toml"))
    return ({k: s[k] for k in ("seed", "tests", "best_fitness", "evaluations",
                               "heldout_error", "generations")},
            [m.read_text() for m in models])


def test_infer_over_seeds_equals_single_runs(tmp_path, target_a):
    from ti_tendon.studies import planar_ga

    kw = dict(config=GAConfig(**GA_TINY), progress=False, n_heldout=10, figures=False,
              recording=False)
    res = planar_ga.run_seeds(target_a, "systematic", 2, [5, 7], out=tmp_path / "m",
                              workers=1, **kw)
    assert res["seeds"] == [5, 7]
    for s in (5, 7):
        planar_ga.run(target_a, "systematic", 2, seed=s, out=tmp_path / f"one{s}", **kw)
        assert _ga_comparable(tmp_path / "m" / f"seed_{s}") == \
            _ga_comparable(tmp_path / f"one{s}")
    disk = json.loads((tmp_path / "m" / "seeds.json").read_text())
    assert disk["seeds"] == [5, 7] and set(disk["heldout_error"]) == {"5", "7"}
    # resuming a finished multi-seed run changes nothing
    planar_ga.run_seeds(target_a, "systematic", 2, [5, 7], out=tmp_path / "m", workers=1,
                        resume=True, **kw)
    assert _ga_comparable(tmp_path / "m" / "seed_5") == _ga_comparable(tmp_path / "one5")


def test_dask_run_equals_the_local_pool(tmp_path, target_a):
    """explore (1 run, 1 test) and infer over two seeds through a local Dask
    scheduler and worker equal the local pool's results for the same seeds."""
    distributed = pytest.importorskip("distributed")
    from ti_tendon.studies import eea as study
    from ti_tendon.studies import planar_ga

    kw = dict(runs=1, n_tests=1, seed=6, config=EEAConfig(**EEA_TINY), progress=False,
              figures=False)
    local = study.run("winslow", workers=1, out=tmp_path / "local", **kw)
    gkw = dict(config=GAConfig(**GA_TINY), progress=False, n_heldout=10, figures=False,
               recording=False)
    planar_ga.run_seeds(target_a, "systematic", 2, [5, 7], out=tmp_path / "glocal", workers=1,
                        **gkw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None,
                                  env={"TI_SKIP_VERSION_CHECK": "ON"}) as cluster:
        dask = study.run("winslow", scheduler=cluster.scheduler_address,
                         out=tmp_path / "dask", **kw)
        planar_ga.run_seeds(target_a, "systematic", 2, [5, 7], out=tmp_path / "gdask",
                            scheduler=cluster.scheduler_address, **gkw)
    for s in (5, 7):
        assert _ga_comparable(tmp_path / "gdask" / f"seed_{s}") == \
            _ga_comparable(tmp_path / "glocal" / f"seed_{s}")
        assert (tmp_path / "gdask" / f"seed_{s}" / "checkpoint.npz").exists()
    for arm in ("disagreement", "random"):
        assert dask["arms"][arm]["error"] == local["arms"][arm]["error"]
        assert dask["arms"][arm]["tests"] == local["arms"][arm]["tests"]
    assert (tmp_path / "dask" / "runs" / "disagreement_00.npz").exists()   # by the driver
    disk = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert disk["ran_on"].startswith("scheduler")

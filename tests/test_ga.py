"""Planar topology inference by GA (paper §II-B, §II-D): fitness, operators,
lattice, targets, the loop, checkpoints and the ``infer`` command.

Runs are tiny (a handful of individuals, a few generations, short stagnation)
so the whole file stays well under a minute and a half.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ti_tendon import cli
from ti_tendon.inference import (GAConfig, PlanarGA, build_lattice, crossover, crowding_pairing,
                                 crowding_replace, fitness_from_errors, genome_distance,
                                 init_population, load_target, mutate, per_test_errors, total_error)
from ti_tendon.inference.fitness import fitness
from ti_tendon.inference.ga import load_checkpoint, save_checkpoint
from ti_tendon.studies import planar_ga

TINY = dict(population=6, stagnation=3, max_generations=6, max_iter=300, tol=1e-4,
            stagnation_tol=1e-4)


# ---- fitness ------------------------------------------------------------------
def test_fitness_formula_by_hand():
    observed = np.array([[[1.0, 0, 0], [0, 2.0, 0]],        # test 1: two grounded nodes
                         [[0, 1.0, 0], [3.0, 4.0, 0]]])     # test 2
    predicted = np.array([[[1.0, 0, 0], [0, 1.0, 0]],       # ε_1 = 0/1 + 1/2 = 0.5
                          [[0, 0, 0], [3.0, 4.0, 0]]])      # ε_2 = 1/1 + 0/5 = 1.0
    eps = per_test_errors(predicted, observed)
    np.testing.assert_allclose(eps, [0.5, 1.0])
    # ε = ½ · mean(0.5, 1.0) + ½ · max = 0.375 + 0.5
    assert total_error(eps) == pytest.approx(0.875)
    assert fitness(predicted, observed) == pytest.approx(0.125)
    # direction matters, not only magnitude: same |F| rotated by 90° → |ΔF|/|F| = √2
    assert per_test_errors([[[0, 1.0, 0]]], [[[1.0, 0, 0]]])[0] == pytest.approx(np.sqrt(2))
    # batched over a population axis, NaN → −inf
    batch = np.stack([predicted, observed])
    np.testing.assert_allclose(fitness(batch, observed), [0.125, 1.0])
    assert fitness_from_errors(np.array([[np.nan, 0.1]]))[0] == -np.inf


# ---- operators ---------------------------------------------------------------
def test_crowding_replacement_rule():
    # straight pairing when d(a,ca)+d(b,cb) <= d(a,cb)+d(b,ca), crosswise otherwise
    assert crowding_pairing(1.0, 1.0, 3.0, 3.0)
    assert crowding_pairing(2.0, 2.0, 2.0, 2.0)         # ties: straight
    assert not crowding_pairing(3.0, 3.0, 1.0, 1.0)
    np.testing.assert_array_equal(crowding_pairing([1, 5], [1, 5], [3, 1], [3, 1]),
                                  [True, False])
    # a child replaces the parent it competes with when at least as fit
    np.testing.assert_array_equal(
        crowding_replace([0.5, 0.5, 0.5, np.nan, 0.2], [0.6, 0.5, 0.4, 0.1, np.nan]),
        [True, True, False, True, False])


def test_crowding_in_a_generation(lattice_a, target_a):
    """In one GA step every slot keeps its parent or takes the child it competed
    with, and only a child at least as fit as that parent gets in."""
    cfg = GAConfig(**TINY)
    ga = PlanarGA.start(lattice_a, cfg, np.random.default_rng(3))
    tests = target_a.systematic_tests()[:1]
    ga.add_test(tests[0], target_a.observe(tests)[0])
    before_pop, before_fit = ga.population.copy(), ga.fitness.copy()
    ga.step()
    for i in range(cfg.population):
        if not np.array_equal(ga.population[i], before_pop[i]):
            assert ga.fitness[i] >= before_fit[i]
    assert ga.fitness.max() >= before_fit.max()


def test_crossover_patch(lattice_a):
    lat = lattice_a
    mask = lat.patch(lat.node(1, 1), lat.node(2, 3))   # rows 1–2 × cols 1–3
    # 2 rows × 2 horizontals + 3 verticals + 2 cells × 2 diagonals
    assert mask.sum() == 4 + 3 + 4
    ends = lat.link_rc[mask]
    assert ends[..., 0].min() >= 1 and ends[..., 0].max() <= 2
    assert ends[..., 1].min() >= 1 and ends[..., 1].max() <= 3
    assert np.array_equal(mask, lat.patch(lat.node(2, 3), lat.node(1, 1)))   # symmetric
    assert np.array_equal(mask, lat.patch(lat.node(2, 1), lat.node(1, 3)))   # any corners
    assert lat.patch(lat.node(0, 0), lat.node(4, 4)).all()
    assert lat.patch(lat.node(2, 0), lat.node(2, 4)).sum() == 4           # one row
    rng = np.random.default_rng(0)
    a, b = init_population(rng, lat, 2, GAConfig())
    ca, cb, m = crossover(np.random.default_rng(5), a, b, lat)
    assert m.any()
    np.testing.assert_array_equal(ca[m], b[m])
    np.testing.assert_array_equal(cb[m], a[m])
    np.testing.assert_array_equal(ca[~m], a[~m])
    np.testing.assert_array_equal(cb[~m], b[~m])


def test_mutation_is_gaussian_point_mutation(lattice_a):
    lat = lattice_a
    rng = np.random.default_rng(1)
    pop = init_population(rng, lat, 200, (0.97, 1.15))
    assert np.all(pop >= 0.97 * lat.span) and np.all(pop <= 1.15 * lat.span)
    kids = mutate(rng, pop, lat, links=2.0, sigma=0.01, clamp=(0.9, 1.5))
    changed = kids != pop
    assert changed.any(axis=1).all()                   # every child mutated
    assert 1.5 < changed.sum(axis=1).mean() < 3.5      # ~2 links each
    step = ((kids - pop) / lat.span)[changed]
    assert abs(step.mean()) < 0.002 and 0.008 < step.std() < 0.012
    assert np.all(kids >= 0.9 * lat.span - 1e-12) and np.all(kids <= 1.5 * lat.span + 1e-12)
    assert genome_distance(pop, pop, lat).max() == 0


# ---- lattice and targets ---------------------------------------------------------
@pytest.mark.parametrize("name", ["a", "winslow"])
def test_lattice_matches_target(name):
    target = load_target(name)
    lat = build_lattice(target)
    m = lat.model
    assert lat.n_links == m.n_elements == 72 and m.n_user_nodes == 25
    kinds = [n.split("_")[0] for n in m.element_names]
    assert [kinds.count(k) for k in "hvdu"] == [20, 20, 16, 16]
    pairs = {tuple(sorted(p)) for p in lat.link_nodes.tolist()}
    assert len(pairs) == 72                              # no duplicate links
    # the two diagonals of a cell share no node (they cross without touching)
    d = lat.link_nodes[[k.startswith("d_") for k in m.element_names]]
    u = lat.link_nodes[[k.startswith("u_") for k in m.element_names]]
    assert len(d) == len(u) == 16
    assert all(not set(a) & set(b) for a, b in zip(d, u))
    # the lattice spans the target's bounding box ...
    tpos = target.model.positions
    np.testing.assert_allclose(m.positions[:, :2].min(axis=0), tpos[:, :2].min(axis=0))
    np.testing.assert_allclose(m.positions[:, :2].max(axis=0), tpos[:, :2].max(axis=0))
    # ... with its inputs and grounded nodes where the target has them
    np.testing.assert_allclose(m.positions[lat.input_index], tpos[target.input_index])
    np.testing.assert_allclose(m.positions[lat.grounded_index], tpos[target.grounded_index])
    assert set(np.nonzero(m.fixed)[0]) == set(lat.grounded_index.tolist())
    assert not m.fixed[lat.input_index].any()
    assert all(e.modulus == target.lattice_modulus and e.area == target.lattice_area
               for e in m.elements)


def test_bundled_targets_tests_and_responses():
    a = load_target("a")
    sys_tests = a.systematic_tests()
    assert sys_tests.shape == (9, 1, 3)
    mags = np.linalg.norm(sys_tests[:, 0], axis=1)
    angles = np.degrees(np.arctan2(sys_tests[:, 0, 1], sys_tests[:, 0, 0]))
    np.testing.assert_allclose(mags, np.repeat([0.5, 1.0, 1.5], 3))
    np.testing.assert_allclose(angles, np.tile([45.0, 90.0, 135.0], 3))
    assert np.all(sys_tests[:, 0, 1] > 0)                           # upward component
    reac = a.observe(sys_tests)
    np.testing.assert_allclose(reac.sum(axis=1), -sys_tests[:, 0], atol=1e-6)
    assert np.linalg.norm(reac, axis=2).min() > 0.1                 # both feet loaded
    w = load_target("winslow")
    assert w.inputs == ("int_l", "ee", "int_r") and w.grounded == ("term", "prox")
    assert np.allclose(w.model.positions[w.grounded_index, 0], 50.0)   # centreline
    tests = w.random_tests(np.random.default_rng(0), 20)
    mags = np.linalg.norm(tests, axis=2)
    assert mags.min() >= 0.2 and mags.max() <= 1.2                  # capped
    assert np.all(tests[..., 1] < 0)                                # downward
    for k, i in enumerate(w.input_index):                           # along the tendon
        e = next(e for e in w.model.elements if i in e.nodes)
        other = e.nodes[1] if e.nodes[0] == i else e.nodes[0]
        d = w.model.positions[i] - w.model.positions[other]
        np.testing.assert_allclose(tests[:, k] / mags[:, k, None], np.tile(d / np.linalg.norm(d),
                                                                          (20, 1)), atol=1e-12)
    reac = w.observe(tests)
    np.testing.assert_allclose(reac.sum(axis=1), -tests.sum(axis=1), atol=1e-6)


# ---- the loop --------------------------------------------------------------------
def _short_run(target, lattice, seed, n_tests=2, **over):
    cfg = GAConfig(**{**TINY, **over})
    ga = PlanarGA.start(lattice, cfg, np.random.default_rng(seed))
    tests = target.systematic_tests()[:n_tests]
    obs = target.observe(tests)
    first = []
    for k in range(n_tests):
        ga.add_test(tests[k], obs[k])
        first.append(ga.best()[1])
        ga.evolve()
    return ga, first


def test_short_run_improves_and_is_reproducible(target_a, lattice_a):
    ga, first = _short_run(target_a, lattice_a, seed=11, n_tests=2, population=8,
                           stagnation=5, max_generations=12)
    best = [h[3] for h in ga.history]
    # within each test the best fitness never decreases, and it improved overall
    for t in (1, 2):
        seg = [h[3] for h in ga.history if h[2] == t]
        assert all(b2 >= b1 for b1, b2 in zip(seg, seg[1:]))
    seg1 = [h[3] for h in ga.history if h[2] == 1]
    assert seg1[-1] > seg1[0]
    again, _ = _short_run(target_a, lattice_a, seed=11, n_tests=2, population=8,
                          stagnation=5, max_generations=12)
    np.testing.assert_array_equal(ga.population, again.population)
    assert ga.history == again.history and ga.evaluations == again.evaluations
    other, _ = _short_run(target_a, lattice_a, seed=12, n_tests=2, population=8,
                          stagnation=5, max_generations=12)
    assert not np.array_equal(ga.population, other.population)
    assert len(best) == ga.generation + 2                   # one row per generation + per test


def test_evaluation_count_and_stagnation(target_a, lattice_a):
    ga, _ = _short_run(target_a, lattice_a, seed=2, n_tests=2, stagnation=2,
                       max_generations=50, stagnation_tol=1.0)   # nothing counts as progress
    # each test: the population on the new test, then exactly `stagnation` generations
    P = 6
    assert ga.generation == 4
    assert ga.evaluations == P * 1 + 2 * P * 1 + P * 1 + 2 * P * 2


def test_checkpoint_round_trip(tmp_path, target_a, lattice_a):
    ga, _ = _short_run(target_a, lattice_a, seed=4, n_tests=1)
    meta, arrays = ga.state_dict()
    save_checkpoint(tmp_path / "c.npz", meta, arrays)
    back = PlanarGA.from_state_dict(lattice_a, *load_checkpoint(tmp_path / "c.npz"))
    tests = target_a.systematic_tests()[1:2]
    obs = target_a.observe(tests)
    for g in (ga, back):
        g.add_test(tests[0], obs[0])
        g.step()
        g.step()
    np.testing.assert_array_equal(ga.population, back.population)
    np.testing.assert_array_equal(ga.fitness, back.fitness)
    assert ga.history == back.history


# ---- the study: outputs, kill and resume --------------------------------------------
RUN = dict(config=GAConfig(**TINY), progress=False, n_heldout=10)


def _comparable(out):
    s = json.loads((Path(out) / "summary.json").read_text())
    keys = ("target", "seed", "tests", "best_fitness", "evaluations", "heldout_error",
            "generations")
    models = sorted(Path(out).glob("best_after_test_*.toml"))
    return {k: s[k] for k in keys}, [m.read_text() for m in models]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, target_a):
    out = tmp_path_factory.mktemp("full")
    summary = planar_ga.run(target_a, "systematic", 3, seed=5, out=out, figures=False,
                            recording=False, **RUN)
    assert len(summary["best_fitness"]) == 3
    return out


def test_kill_and_resume_equals_uninterrupted(tmp_path, target_a, full_run):
    class Killed(KeyboardInterrupt):
        pass

    def kill(ga):                       # interrupt in the middle of the second test
        if ga.n_tests == 2 and ga.generation_in_test == 2:
            raise Killed

    with pytest.raises(Killed):
        planar_ga.run(target_a, "systematic", 3, seed=5, out=tmp_path / "cut",
                      figures=False, recording=False, on_generation=kill, **RUN)
    meta, _ = load_checkpoint(tmp_path / "cut" / planar_ga.CHECKPOINT)
    assert meta["study"]["done"] == 1
    planar_ga.run(target_a, "systematic", 3, seed=5, out=tmp_path / "cut", resume=True,
                  figures=False, recording=False, **RUN)
    assert _comparable(tmp_path / "cut") == _comparable(full_run)
    # resuming a finished run changes nothing
    planar_ga.run(target_a, "systematic", 3, seed=5, out=tmp_path / "cut", resume=True,
                  figures=False, recording=False, **RUN)
    assert _comparable(tmp_path / "cut") == _comparable(full_run)
    # a checkpoint of another run is refused
    with pytest.raises(planar_ga.StudyError, match="another run"):
        planar_ga.run(target_a, "systematic", 3, seed=6, out=tmp_path / "cut", resume=True,
                      figures=False, recording=False, **RUN)


KILL_SCRIPT = """
import os, signal, sys
from ti_tendon.inference import GAConfig, load_target
from ti_tendon.studies import planar_ga

def kill(ga):
    if ga.n_tests == 3 and ga.generation_in_test == 1:
        os.kill(os.getpid(), signal.SIGKILL)

planar_ga.run(load_target("a"), "systematic", 3, seed=5, out=sys.argv[1], figures=False,
              recording=False, config=GAConfig(**{tiny!r}), progress=False, n_heldout=10,
              on_generation=kill)
"""


def test_sigkill_and_resume_equals_uninterrupted(tmp_path, target_a, full_run):
    """A real SIGKILL (no cleanup at all) in the third test, then --resume."""
    import subprocess
    import sys

    out = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", KILL_SCRIPT.format(tiny=TINY), str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr[-2000:]
    meta, _ = load_checkpoint(out / planar_ga.CHECKPOINT)
    assert meta["study"]["done"] == 2
    assert not list(out.glob(".*.tmp"))          # no half-written files left behind
    planar_ga.run(target_a, "systematic", 3, seed=5, out=out, resume=True, figures=False,
                  recording=False, **RUN)
    assert _comparable(out) == _comparable(full_run)


def test_infer_command_writes_everything(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(planar_ga, "GAConfig", lambda **kw: GAConfig(**TINY))
    monkeypatch.setattr(planar_ga, "N_HELDOUT", 10)
    out = tmp_path / "w"
    rc = cli.main(["infer", "winslow", "--tests", "random", "--n-tests", "2", "--seed", "3",
                   "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["target"] == "winslow" and s["seed"] == 3
    assert np.asarray(s["tests"]).shape == (2, 3, 3)
    for key in ("best_fitness", "evaluations", "heldout_error"):
        assert len(s[key]) == 2
    assert s["evaluations"][0] < s["evaluations"][1]
    assert all(h is not None and h >= 0 for h in s["heldout_error"])
    for name in ("fig_networks.png", "fig_fitness.png", "evolution.rrd",
                 "best_after_test_01.toml", "best_after_test_02.toml", planar_ga.CHECKPOINT):
        assert (out / name).stat().st_size > 0, name
    assert (out / "fig_networks.png").read_bytes()[:4] == b"\x89PNG"
    import ti_tendon
    best = ti_tendon.load(out / "best_after_test_02.toml")
    assert best.n_elements == 72 and best.extras["lattice"]["target"] == "winslow"
    assert best.extras["lattice"]["fitness"] == pytest.approx(s["best_fitness"][1])
    assert "winslow" in capsys.readouterr().err
    # the recording: best network per generation and the best fitness over generations
    from rerun.chunk import RrdReader

    chunks = {}
    for ch in RrdReader(str(out / "evolution.rrd")).stream():
        chunks.setdefault(ch.entity_path, []).append(ch.to_record_batch())
    assert "/fitness" in chunks, sorted(chunks)
    for prefix in ("/network/strings/", "/target/strings/"):      # one entity per element
        assert any(e.startswith(prefix) for e in chunks), sorted(chunks)
    gens = [g for rb in chunks["/fitness"] for g in rb.column("generation").to_pylist()]
    assert min(gens) == 0 and max(gens) == s["generations"][-1]


# ---- bad input: one clear line -------------------------------------------------------
GOOD_A = (Path(planar_ga.__file__).resolve().parent.parent / "data" / "targets" / "a.toml")


def _variant(tmp_path, old, new, name="bad.toml"):
    text = GOOD_A.read_text()
    assert old in text
    p = tmp_path / name
    if new is None:                     # cut the file from `old` on
        p.write_text(text[: text.index(old)])
    else:
        p.write_text(text.replace(old, new))
    return p


@pytest.mark.parametrize("old,new,needle", [
    ('inputs = ["apex"]', 'inputs = ["apexx"]', "unknown node 'apexx'"),
    ("[inference]", None, "no [inference] section"),
    ("[inference]", "[inferense]", "unknown section or key 'inferense'"),
    ('grounded = ["foot_l", "foot_r"]', 'grounded = ["foot_l"]', "fixed nodes"),
    ("position = [50.0, 30.0]", "position = [51.0, 30.0]", "not on the 5x5 grid"),
    ("magnitudes = [0.5, 1.0, 1.5]", "magnitudes = [0.5, -1.0, 1.5]", "positive"),
    ("angle = [45.0, 135.0]", "angle = [135.0, 45.0]", "lo <= hi"),
    ('tests = "systematic"', 'tests = "clever"', "test kind"),
    ("lattice = {", "latice = {", "unknown key(s) latice"),
    ("[inference]\n", "[inference]\nga = { populaton = 8 }\n", "unknown key(s) populaton"),
    ("[inference]\n", "[inference]\nga = { population = 7 }\n", "even number"),
    ("name = \"apex\"\nposition", "name = \"apex\"\nposition = [1, 2]\nposition", "TOML"),
])
def test_bad_target_files_one_line(tmp_path, capsys, old, new, needle):
    bad = _variant(tmp_path, old, new)
    rc = cli.main(["infer", str(bad), "--tests", "systematic", "--n-tests", "1",
                   "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and str(bad) in lines[0] and needle in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv,needle", [
    (["infer", "no_such_target"], "no such target file"),
    (["infer", "winslow", "--tests", "systematic"], "no 'systematic' tests"),
    (["infer", "a", "--tests", "systematic", "--n-tests", "10"], "only 9 systematic"),
])
def test_bad_runs_one_line(tmp_path, capsys, argv, needle):
    rc = cli.main(argv + ["--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "out").exists()

"""Test choosers (issue 20): the registry, each chooser's contract on a known
case, the presets, the diagnosis, the generated targets.  Tiny configs: the
file stays within seconds per test."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ti_tendon.inference import build_lattice
from ti_tendon.inference import choosers as ch
from ti_tendon.inference.eea import (EEAConfig, EEARun, choose_test,
                                     evaluate_population, make_heldout, objective_from,
                                     observe, paper_objective_from, run_seeds, solve_pairs)
from ti_tendon.studies import eea as study

from conftest import EEA_TINY

TINY = EEA_TINY
DOWN = np.array([0.0, -1.0, 0.0])


@pytest.fixture(scope="module")
def lat(winslow):
    return build_lattice(winslow)


class FixedContext(ch.ChoiceContext):
    """A context whose candidate stream is a fixed list."""

    def __init__(self, *a, fixed=None):
        super().__init__(*a)
        self.fixed = fixed

    def candidates(self):
        return self.fixed.copy()


def _left_variants(lat, factors):
    """The lattice at span, and copies whose links at the left input are
    lengthened by ``factors`` (so the models differ only when that input pulls)."""
    a = lat.span.copy()
    left = lat.input_index[0]
    idx = [k for k, (i, j) in enumerate(lat.link_nodes) if left in (i, j)]
    out = [a]
    for f in factors:
        b = a.copy()
        b[idx] *= f
        out.append(b)
    return out


def _candidates():
    """Four candidates: one input each at 0.8 N (right, middle, left), and all
    three lightly; the left one (index 2) is where the models differ."""
    cand = np.zeros((4, 3, 3))
    cand[0, 2] = cand[1, 1] = cand[2, 0] = 0.8 * DOWN
    cand[3] = 0.3 * DOWN
    return cand


def _context(winslow, lat, groups, tests, cand, config=None):
    """Populations of the given genomes (one list per population) evaluated on
    ``tests``; a `FixedContext` over ``cand``."""
    cfg = config or EEAConfig(**{**TINY, "max_iter": 20000, "tol": 1e-9,
                                 "candidate_max_iter": 20000, "candidate_tol": 1e-9})
    obs = observe(winslow, tests)
    pops = [evaluate_population(lat, np.array(g), tests, obs, cfg)[0] for g in groups]
    rngs = {"candidates": np.random.default_rng(0), "random_tests": np.random.default_rng(1)}
    return FixedContext(lat, winslow, cfg, pops, tests, obs, rngs, fixed=cand)


def _oracle_disagreement(lat, a, b, cand, scales):
    x0 = lat.model.positions[lat.input_index][None]
    out = []
    for c in cand:
        pa = solve_pairs(lat, a[None], c[None], max_iter=20000, tol=1e-10)
        pb = solve_pairs(lat, b[None], c[None], max_iter=20000, tol=1e-10)
        da = ch.stacked(pa.reaction, pa.location - x0, scales)
        db = ch.stacked(pb.reaction, pb.location - x0, scales)
        out.append(float(np.linalg.norm(da - db)))
    return np.array(out)


# ---- the registry -------------------------------------------------------------------
def test_registry_names_aliases_and_a_new_chooser(winslow, lat, monkeypatch):
    assert set(ch.names()) >= {"random", "disagreement", "committee", "coverage"}
    assert isinstance(ch.get("intelligent"), ch.DisagreementChooser)   # the old arm name
    with pytest.raises(ValueError, match="unknown test chooser"):
        ch.get("loudest")
    with pytest.raises(ValueError):
        EEARun.start(winslow, lat, EEAConfig(**TINY), "loudest", 0, 0, None)

    class FirstCandidate(ch.Chooser):            # a new chooser: one class + one name
        name = "first"

        def choose(self, ctx):
            cand = ctx.candidates()
            return ch.Pick(cand[0].copy(), {"how": self.name})

    monkeypatch.setitem(ch.CHOOSERS, "first", FirstCandidate)
    cfg = EEAConfig(**TINY)
    run = EEARun.start(winslow, lat, cfg, "first", 3, 0, make_heldout(winslow, 3, cfg.heldout))
    run.cycle()
    expected = winslow.random_tests(np.random.default_rng(run_seeds(3, 0)["candidates"]),
                                    cfg.candidates)[0]   # the first of the candidate stream
    rec = run.cycle()
    assert rec["how"] == "first"
    np.testing.assert_array_equal(run.tests[1], expected)


# ---- each chooser's contract on a known case ------------------------------------------
def test_disagreement_picks_the_load_where_the_models_differ(winslow, lat):
    """Two models that differ only at the left input: the chosen test pulls the
    left input; it is the argmax of separately solved disagreements, and the
    chooser equals today's `choose_test` (same pick, same score)."""
    a, b = _left_variants(lat, [1.05])
    cand = _candidates()
    f0 = (0.3 * DOWN)[None].repeat(3, axis=0)[None]
    ctx = _context(winslow, lat, [[a], [b]], f0, cand)
    pick = ch.get("disagreement").choose(ctx)
    oracle = _oracle_disagreement(lat, a, b, cand, ctx.scales())
    assert pick.record["candidate_index"] == int(np.argmax(oracle)) == 2
    np.testing.assert_array_equal(pick.test, cand[2])
    assert np.sort(oracle)[-1] > 3 * np.sort(oracle)[-2]
    # (the unloaded inputs' networks can settle in other equilibria from another
    # start, so only the decisive score is compared)
    assert pick.scores[2] == pytest.approx(oracle[2], rel=0.02)
    anchors = [(f0, p.positions[0], p.reaction[0]) for p in ctx.pops]
    c = ctx.config
    old = choose_test(lat, [a, b], cand, ctx.scales(), anchors=anchors, mode=c.candidate_mode,
                      verify=c.candidate_verify, warm=c.candidate_warm,
                      max_iter=c.candidate_max_iter, tol=c.candidate_tol)
    assert old.index == pick.record["candidate_index"]
    np.testing.assert_array_equal(old.disagreement, pick.scores)


def test_committee_spread_and_members(winslow, lat):
    """Five models that differ only at the left input: the committee has five
    members (the best of each population first) and picks the left pull; its
    score is the RMS spread about the committee's mean (½‖d_A − d_B‖ for two)."""
    models = _left_variants(lat, [1.02, 1.04, 1.06, 1.08])
    cand = _candidates()
    f0 = (0.3 * DOWN)[None].repeat(3, axis=0)[None]
    ctx = _context(winslow, lat, [models[:3], models[3:]], f0, cand)
    pick = ch.get("committee").choose(ctx)
    assert pick.record["committee_size"] == 5
    members = [tuple(m[:2]) for m in pick.record["models"]]
    assert members[:2] == [(0, ctx.pops[0].best_index()), (1, ctx.pops[1].best_index())]
    assert len(set(members)) == 5
    assert pick.record["candidate_index"] == 2
    d = np.random.default_rng(0).normal(size=(2, 7, 4))
    np.testing.assert_allclose(ch.spread(d), 0.5 * np.linalg.norm(d[0] - d[1], axis=1))
    # distinct topologies first: a model with the same taut-link pattern as a member
    # is passed over for a less fit one with another pattern
    p2 = ctx.pops[0].take(np.array([0, 0, 1]))     # a duplicate of row 0 as row 1
    p2.eps = p2.eps + np.array([[0.0], [0.0], [0.5]])
    picked = ch.committee_members([p2], 2)
    assert picked[0] == (0, 0) and picked[1] == (0, 2)   # the duplicate is skipped


def test_coverage_avoids_a_test_already_done(winslow, lat):
    """With the left pull already done, disagreement picks it again (the models
    still differ most there); coverage's discount is 0 there and it picks
    another candidate."""
    a, b = _left_variants(lat, [1.05])
    cand = _candidates()
    done = np.stack([(0.3 * DOWN)[None].repeat(3, axis=0), cand[2]])
    ctx = _context(winslow, lat, [[a], [b]], done, cand)
    dis = ch.get("disagreement").choose(ctx)
    cov = ch.get("coverage").choose(ctx)
    assert dis.record["candidate_index"] == 2
    assert cov.record["candidate_index"] != 2
    assert cov.scores[2] == 0.0 and cov.record["discount"] > 0.5
    ell = ch.coverage_length(winslow)
    assert ell == pytest.approx(0.1 * 1.0 * np.sqrt(3))
    disc = ch.coverage_discount(np.array([[1.0, 0.0], [1.0 + ell, 0.0]]), np.array([[1.0, 0.0]]),
                                ell)
    np.testing.assert_allclose(disc, [0.0, 1.0 - np.exp(-0.5)])


def test_random_chooser_draws_from_the_random_stream(winslow, lat):
    ctx = _context(winslow, lat, [[lat.span]], (0.3 * DOWN)[None].repeat(3, axis=0)[None],
                   _candidates())
    ctx.rngs["random_tests"] = np.random.default_rng(42)
    pick = ch.get("random").choose(ctx)
    np.testing.assert_array_equal(pick.test, winslow.random_test(np.random.default_rng(42)))
    assert pick.scores is None and pick.record == {"how": "random"}


# ---- presets, the paper's objective, restart from the single best ---------------------
def test_paper_preset_and_objective(winslow, lat, monkeypatch):
    c = study.default_config("paper")
    assert (c.test_space, c.population, c.n_populations, c.restart, c.candidates,
            c.stagnation, c.objective, c.heldout) == ("vertical", 60, 2, "shared", 2000, 150,
                                                      "paper", 100)
    assert study.default_config("ours") == study.default_config() == EEAConfig()
    # the paper's per-test objective by hand: |dR| + |dx|
    held = make_heldout(winslow, 0, 2)
    r = held.obs.reaction.copy()
    u = held.obs.displacement.copy()
    r[0, 0, 0] += 3.0
    r[0, 1, 1] += 4.0            # |dR| = 5 N
    u[1, 2, 0] += 2.0            # |dx| = 2 mm
    np.testing.assert_allclose(paper_objective_from(r, u, held), [5.0, 2.0])
    assert objective_from(held.obs.reaction, held.obs.displacement, held).max() == 0.0
    # restart "shared": every population restarts from the single best model
    import ti_tendon.inference.eea as eea_mod
    seen = []
    real = eea_mod.generation

    def spy(rng, lattice, pops, tests, obs, config):
        if len(tests) == 2 and not seen:
            seen.append([p.rest[0].copy() for p in pops])
        return real(rng, lattice, pops, tests, obs, config)

    monkeypatch.setattr(eea_mod, "generation", spy)
    cfg = EEAConfig(**{**TINY, "restart": "shared", "objective": "paper"})
    run = EEARun.start(winslow, lat, cfg, "random", 1, 0, make_heldout(winslow, 1, cfg.heldout))
    rec = run.cycle()
    best = run.best()[1].copy()
    rec = run.cycle()
    np.testing.assert_array_equal(seen[0][0], best)
    np.testing.assert_array_equal(seen[0][1], best)
    assert rec["error"] == rec["error_paper"] != rec["error_normalised"]


# ---- the diagnosis and the summary ---------------------------------------------------
def test_diagnosis_and_summary_with_every_arm(tmp_path):
    from scipy import stats

    cfg = EEAConfig(**{**TINY, "diagnose": 20})
    s = study.run("winslow", runs=1, n_tests=2, seed=2, workers=1, out=tmp_path, config=cfg,
                  progress=False, arms=("committee", "coverage", "random"))
    assert set(s["arms"]) == {"committee", "coverage", "random"}
    assert set(s["p_values_by_arm"]) == {"committee", "coverage"}
    assert s["p_values"] == s["p_values_by_arm"]["committee"]
    for arm in ("committee", "coverage"):
        a = s["arms"][arm]
        assert len(a["error"][0]) == 2 and a["diagnosis"]["spearman"][0][0] is None
        rec = json.loads((tmp_path / "runs" / f"{arm}_00.json").read_text())["records"][1]
        d = rec["diagnosis"]
        assert d["n"] == 20 and len(d["score"]) == len(d["true_error"]) == 20
        rho = stats.spearmanr(d["score"], d["true_error"]).statistic
        assert d["spearman"] == pytest.approx(rho, abs=0.02)
        assert d["objective"] == "normalised" and d["spearman"] == d["spearman_normalised"]
        assert -1.0 <= d["spearman_paper"] <= 1.0
        assert a["diagnosis"]["spearman"][0][1] == pytest.approx(d["spearman"], abs=1e-9)
        assert 0.0 <= a["test_spread"][0]["repeat_fraction"] <= 1.0
        assert 0.0 <= a["stall_fraction"][0] <= 1.0
    assert s["arms"]["random"]["diagnosis"]["spearman"] == [[None, None]]
    assert (tmp_path / "fig11_error.png").exists() and (tmp_path / "score_vs_error.png").exists()
    assert s["finished"] and s["wall_seconds"] > 0


# ---- generated targets -----------------------------------------------------------------
def test_generated_targets_pass_the_identifiability_check(tmp_path):
    from ti_tendon.inference.generate import generate_targets, grounds_ok
    from ti_tendon.inference.identify import check_identifiable
    from ti_tendon.inference.targets import load_target

    paths = generate_targets(3, 5, tmp_path / "a")
    again = generate_targets(2, 5, tmp_path / "b")            # target k does not depend on n
    assert [p.read_text() for p in again] == [p.read_text() for p in paths[:2]]
    for p in paths:
        t = load_target(p)
        assert 8 <= len(t.model.elements) <= 16
        assert 1 <= t.n_inputs <= 3 and 2 <= t.n_grounded <= 3
        g = t.model.positions[t.grounded_index][:, :2]
        assert grounds_ok(g)
        for space in ("declared", "vertical"):
            tests = t.random_tests(np.random.default_rng(9), 3, space)
            check_identifiable(t, tests, locations=True)     # raises if not identifiable
        build_lattice(t)                                      # on the lattice's grid
    assert not grounds_ok([[50.0, 100.0], [50.0, 75.0]])       # winslow's: one vertical line
    assert not grounds_ok([[0.0, 100.0], [50.0, 100.0], [100.0, 100.0]])


def test_explore_over_generated_targets(tmp_path, monkeypatch, capsys):
    """``explore --targets 2``: each generated target's study in its folder,
    and the combined summary with the pooled comparison."""
    from ti_tendon import cli
    from ti_tendon.inference import generate

    monkeypatch.setattr(generate, "CHECK_TESTS", 100)      # the plumbing, not the check
    monkeypatch.setattr(study, "default_config", lambda preset="ours": EEAConfig(**TINY))
    out = tmp_path / "gen"
    assert cli.main(["explore", "--targets", "2", "--seed", "3", "--runs", "2", "--tests", "2",
                     "--workers", "1", "--chooser", "coverage", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert sorted(s["targets"]) == ["gen-3-00", "gen-3-01"] and s["finished"]
    for name, t in s["targets"].items():
        assert set(t["arms"]) == {"coverage", "random"}
        assert (out / name / "summary.json").exists()
    pooled = s["pooled"]
    assert len(pooled["error"]["coverage"]) == 4          # 2 targets x 2 runs
    for a in ("coverage", "random"):                       # normalised: first test = 1 on average
        assert np.mean([r[0] for r in pooled["error"][a]]) == pytest.approx(1.0)
    assert len(pooled["p_values"]) == 2
    table = (out / "table.md").read_text()
    assert table.count("\n") == 4 and "gen-3-01 after 2" in table
    assert "gen-3-01" in capsys.readouterr().err


def test_link_tensions_read_without_the_per_element_loop(winslow, lat):
    """`solve_pairs` reads a lattice's link tensions straight from the
    per-segment tensions (one segment per element): the numbers of
    `Result.tension`, exactly."""
    from ti_tendon.solver import solve

    rng = np.random.default_rng(4)
    rest = rng.uniform(0.98, 1.10, (5, lat.n_links)) * lat.span
    tests = winslow.random_tests(rng, 5)
    sv = solve_pairs(lat, rest, tests, max_iter=400, tol=1e-3)
    res = solve(lat.model, rest_length=rest, loads=lat.loads(tests), max_iter=400, tol=1e-3)
    np.testing.assert_array_equal(sv.tension, res.tension.reshape(5, -1)[:, : lat.n_links])
    assert (sv.tension > 0).any() and (sv.tension == 0).any()      # taut and slack links

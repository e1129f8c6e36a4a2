"""Canonical forms, topological similarity and equivalence classes (issue 13).

Closed forms: a series chain is one spring of compliance Σ L0_i/(E_i A_i);
parallel springs of equal rest length add their E·A.  Reproduction is checked
by solving the canonical model and the original independently here.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

import ti_tendon
from ti_tendon import ModelBuilder
from ti_tendon.errors import StudyError
from ti_tendon.inference.canonical import canonical_form, reduce_network, roles
from ti_tendon.inference.similarity import equivalence_classes, similarity
from ti_tendon.inference.lattice import build_lattice
from ti_tendon.inference.streams import canonical_tests, infer_heldout
from ti_tendon.inference.targets import load_target
from ti_tendon.model_file import model_to_toml

TOL = 1e-9


def embed(lattice, chains, scale=None, slack_factor=3.0):
    """A lattice model whose links in ``chains`` (lists of link names, one list
    per chain) are present and all others 3x their span (slack).  A chain's
    links share its total rest length ``scale[k]`` in proportion to their spans
    (default: each link at its span)."""
    names = lattice.model.element_names
    rest = lattice.span * slack_factor
    for k, chain in enumerate(chains):
        idx = [names.index(n) for n in chain]
        span = lattice.span[idx]
        total = span.sum() if scale is None else scale[k]
        rest[idx] = span * total / span.sum()
    model = lattice.with_rest_lengths(rest)
    nn = model.node_names
    return dataclasses.replace(model, extras={"lattice": {
        "target": "a", "inputs": [nn[i] for i in lattice.input_index],
        "grounded": [nn[i] for i in lattice.grounded_index]}})


# The Y network on target a's lattice: apex r4c2 -> junction r2c2 -> both feet.
Y1 = [["v_r3c2", "v_r2c2"], ["d_r1c1", "d_r0c0"], ["u_r1c2", "u_r0c3"]]
# the same Y by other (bent) chains through other lattice nodes
Y2 = [["d_r3c1", "u_r2c1"], ["v_r1c2", "d_r0c1", "h_r0c0"], ["h_r2c2", "u_r1c3", "v_r0c4"]]
# a V: the apex straight to both feet, no junction
V = [["d_r3c1", "d_r2c0", "v_r1c0", "v_r0c0"], ["u_r3c2", "u_r2c3", "v_r1c4", "v_r0c4"]]


def chain_ends(model, chain):
    """End nodes (names) of a chain of link names."""
    from collections import Counter
    c = Counter()
    for n in chain:
        e = model.elements[model.element_index(n)]
        c.update(model.node_names[i] for i in e.nodes)
    return frozenset(n for n, k in c.items() if k == 1)


def reactions(model, inputs, grounded, tests):
    loads = np.zeros((len(tests), model.n_user_nodes, 3))
    loads[:, [model.node_index(n) for n in inputs]] = tests
    r = ti_tendon.solve(model, loads=loads, tol=TOL, max_iter=400_000)
    assert r.converged.all()
    return (r.reaction[:, [model.node_index(n) for n in grounded]],
            r.positions[:, [model.node_index(n) for n in inputs]])


def test_embedded_structure_reduces_to_it(target_a, lattice_a):
    model = embed(lattice_a, Y1)
    tests = canonical_tests(target_a, "systematic")
    canon, rep = canonical_form(model, target_a, "systematic")
    # exactly the Y: three strings (each a merged chain), one junction
    assert canon.n_elements == 3 and rep["counts"]["junctions"] == 1
    assert sorted(canon.node_names) == ["r0c0", "r0c4", "r2c2", "r4c2"]
    span = dict(zip(lattice_a.model.element_names, lattice_a.span))
    got = {frozenset(canon.node_names[i] for i in e.nodes): e for e in canon.elements}
    for chain in Y1:
        e = got[chain_ends(model, chain)]
        assert sorted(e.name.split("+")) == sorted(chain)
        assert e.rest_length == pytest.approx(sum(span[n] for n in chain), rel=1e-12)
        assert e.modulus * e.area == pytest.approx(100.0, rel=1e-12)   # equal E·A in series
    assert rep["counts"]["strings_removed"] == 72 - 6
    # solving the canonical form reproduces the lattice under every test
    inputs, grounded = roles(model)
    r0, p0 = reactions(model, inputs, grounded, tests)
    r1, p1 = reactions(canon, inputs, grounded, tests)
    scale = np.abs(r0).max()
    assert np.abs(r1 - r0).max() < 1e-6 * scale
    assert np.abs(p1 - p0).max() < 1e-5
    assert rep["check"]["passed"] and rep["check"]["max_reaction_difference_N"] < 1e-6 * scale


def chain_model():
    """g (fixed) -- s1 -- m (free) -- s2 -- i (input), on a line."""
    b = ModelBuilder("chain")
    b.add_node("g", [0.0, 0.0], fixed=True)
    b.add_node("m", [30.0, 0.0])
    b.add_node("i", [70.0, 0.0])
    b.add_string("s1", "g", "m", modulus=1000.0, area=0.1, rest_length=29.0)   # E·A 100 N
    b.add_string("s2", "m", "i", modulus=2000.0, area=0.1, rest_length=39.0)   # E·A 200 N
    return b.finalize()


def test_series_chain_merges_with_series_compliance():
    model = chain_model()
    tests = np.array([[[1.0, 0.0, 0.0]], [[3.0, 1.0, 0.0]]])
    canon, rep = reduce_network(model, ["i"], ["g"], tests)
    assert canon.n_elements == 1 and canon.node_names == ("g", "i")
    e = canon.elements[0]
    compliance = 29.0 / 100.0 + 39.0 / 200.0          # mm/N, springs in series
    assert e.rest_length == pytest.approx(68.0, rel=1e-12)
    assert e.rest_length / (e.modulus * e.area) == pytest.approx(compliance, rel=1e-12)
    assert rep["merged"][0]["kind"] == "series" and rep["merged"][0]["node"] == "m"
    # closed form: the input sits at (L0 + |F| c) along F, in the model and the canonical form
    _, p0 = reactions(model, ["i"], ["g"], tests)
    _, p1 = reactions(canon, ["i"], ["g"], tests)
    for t, f in enumerate(tests[:, 0]):
        expect = f / np.linalg.norm(f) * (68.0 + np.linalg.norm(f) * compliance)
        assert np.allclose(p0[t, 0], expect, atol=1e-6)
        assert np.allclose(p1[t, 0], expect, atol=1e-6)


def v_model():
    """A V: hub hung from two anchors, plus a loose string (slack always)."""
    b = ModelBuilder("V")
    b.add_node("left", [-40.0, 0.0], fixed=True)
    b.add_node("right", [40.0, 0.0], fixed=True)
    b.add_node("hub", [0.0, -30.0])
    b.add_string("l", "left", "hub", modulus=1000.0, area=0.1, rest_length=49.5)
    b.add_string("r", "right", "hub", modulus=1000.0, area=0.1, rest_length=49.5)
    b.add_string("loose", "right", "hub", modulus=1000.0, area=0.1, rest_length=100.0)
    return b.finalize()


def test_string_taut_in_some_tests_is_kept():
    model = v_model()
    # test 1: straight down, both taut; test 2: towards the lower left, only r taut
    tests = np.array([[[0.0, -1.0, 0.0]], [[-1.0, -0.2, 0.0]]])
    canon, rep = reduce_network(model, ["hub"], ["left", "right"], tests)
    assert sorted(canon.element_names) == ["l", "r"]
    taut = {s["string"]: s["taut_in_tests"] for s in rep["strings"]}
    assert taut == {"l": 1, "r": 2}
    assert [s["string"] for s in rep["removed_strings"]] == ["loose"]
    assert rep["merged"] == []          # a loose string is not a parallel partner
    r0, _ = reactions(model, ["hub"], ["left", "right"], tests)
    r1, _ = reactions(canon, ["hub"], ["left", "right"], tests)
    assert np.abs(r1 - r0).max() < 1e-7
    assert np.abs(r0[1, 0]).max() < 1e-12          # the left anchor carries nothing in test 2


def test_parallel_strings_merge_when_exact():
    b = ModelBuilder("pair")
    b.add_node("g", [0.0, 0.0], fixed=True)
    b.add_node("i", [50.0, 0.0])
    b.add_string("p", "g", "i", modulus=1000.0, area=0.1, rest_length=49.0)
    b.add_string("q", "g", "i", modulus=3000.0, area=0.1, rest_length=49.0)   # equal L0
    b.add_string("w", "g", "i", modulus=1000.0, area=0.2, rest_length=48.5)   # taut always
    model = b.finalize()
    # w alone is taut up to 2.06 N; these loads stretch all three beyond 49 mm
    tests = np.array([[[5.0, 0.0, 0.0]], [[8.0, 2.0, 0.0]]])
    canon, rep = reduce_network(model, ["i"], ["g"], tests)
    assert canon.n_elements == 1
    kinds = [(m["kind"], m["exact"]) for m in rep["merged"]]
    assert kinds == [("parallel", "under any load"), ("parallel", "on these tests")]
    e = canon.elements[0]
    assert e.modulus * e.area == pytest.approx(100 + 300 + 200, rel=1e-12)   # E·A adds
    # the combined law on these tests: T = (Σ k_i) L − Σ E_iA_i
    k = 400 / 49.0 + 200 / 48.5
    assert e.rest_length == pytest.approx(600 / k, rel=1e-12)
    r0, p0 = reactions(model, ["i"], ["g"], tests)
    r1, p1 = reactions(canon, ["i"], ["g"], tests)
    assert np.abs(r1 - r0).max() < 1e-8 and np.abs(p1 - p0).max() < 1e-8


def test_similarity_and_groups(target_a, lattice_a):
    # Y2's chains (ending where Y1's do, in the same order) get Y1's total rest
    # lengths, so both embed the same network
    span = dict(zip(lattice_a.model.element_names, lattice_a.span))
    totals = [sum(span[n] for n in c) for c in Y1]
    y1, y2, v = embed(lattice_a, Y1), embed(lattice_a, Y2, scale=totals), embed(lattice_a, V)
    tests = canonical_tests(target_a, "systematic")
    c1, _ = canonical_form(y1, target_a, tests)
    c2, _ = canonical_form(y2, target_a, tests)
    cv, _ = canonical_form(v, target_a, tests)
    s = similarity(c2, c1)
    assert s["score"] == 1.0 and s["matched"] == 3 and s["junctions"]["matched"][0][:2] == [
        "r2c2", "r2c2"]
    sv = similarity(cv, c1)              # V vs Y: no string in common, 2 + 3 unmatched
    assert sv["matched"] == 0 and sv["extra"] == 2 and sv["missing"] == 3 and sv["score"] == 0
    held = target_a.random_tests(np.random.default_rng(5), 8)
    g = equivalence_classes([y1, y2, v], target_a, tests, held, labels=["y1", "y2", "v"])
    net = [m["network_class"] for m in g["models"]]
    fun = [m["function_class"] for m in g["models"]]
    assert net[0] == net[1] != net[2]
    assert fun[0] == fun[1]
    assert g["heldout_difference"][0][1] < 1e-6


def _run(*args, cwd=None):
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    return subprocess.run([sys.executable, "-m", "ti_tendon.cli", "canonical", *args],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=120)


def test_cli_canonical_and_bad_input(tmp_path, lattice_a):
    good = tmp_path / "y.toml"
    good.write_text(model_to_toml(embed(lattice_a, Y1)))
    out, js = tmp_path / "canon.toml", tmp_path / "report.json"
    r = _run(str(good), "--target", "a", "--n-tests", "3", "--out", str(out), "--json", str(js))
    assert r.returncode == 0, r.stderr
    canon = ti_tendon.load(out)
    assert canon.n_elements == 3 and not canon.loads.any()
    assert roles(canon) == (["r4c2"], ["r0c0", "r0c4"])
    import json
    rep = json.loads(js.read_text())
    assert rep["n_tests"] == 3 and rep["check"]["passed"]
    # a model without [lattice]
    bare = tmp_path / "bare.toml"
    bare.write_text(model_to_toml(v_model()))
    r = _run(str(bare), "--target", "a", "--out", str(tmp_path / "x.toml"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "[lattice]" in r.stderr and not (tmp_path / "x.toml").exists()
    # a target whose inputs do not match (winslow has three inputs)
    r = _run(str(good), "--target", "winslow", "--out", str(tmp_path / "x.toml"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "input" in r.stderr and not (tmp_path / "x.toml").exists()
    # more systematic tests than declared; no --out
    r = _run(str(good), "--target", "a", "--n-tests", "12", "--out", str(tmp_path / "x.toml"))
    assert r.returncode == 2 and "only 9 systematic" in r.stderr
    r = _run(str(good), "--target", "a")
    assert r.returncode == 2 and "--out" in r.stderr


def test_cli_group(tmp_path, lattice_a):
    span = dict(zip(lattice_a.model.element_names, lattice_a.span))
    totals = [sum(span[n] for n in c) for c in Y1]
    files = []
    for name, m in (("y1", embed(lattice_a, Y1)), ("y2", embed(lattice_a, Y2, scale=totals)),
                    ("v", embed(lattice_a, V))):
        files.append(tmp_path / f"{name}.toml")
        files[-1].write_text(model_to_toml(m))
    out = tmp_path / "groups"
    r = _run("--group", *map(str, files), "--target", "a", "--n-tests", "3", "--held-out", "5",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "fig_equivalent.png").stat().st_size > 10_000
    assert (out / "fig_similarity.png").stat().st_size > 10_000
    import json
    g = json.loads((out / "classes.json").read_text())
    net = {m["model"]: m["network_class"] for m in g["models"]}
    assert net["y1"] == net["y2"] != net["v"]
    assert "function class" in r.stdout


def test_model_without_roles_raises():
    with pytest.raises(StudyError, match=r"\[lattice\]"):
        roles(v_model())


Y_TARGET = """
name = "Y"
[[nodes]]
name = "foot_l"
position = [0.0, 0.0]
fixed = true
[[nodes]]
name = "foot_r"
position = [100.0, 0.0]
fixed = true
[[nodes]]
name = "apex"
position = [50.0, 30.0]
[[nodes]]
name = "j"
position = [50.0, 15.0]
[[strings]]
name = "stem"
nodes = ["j", "apex"]
modulus = 1000.0
area = 0.1
[[strings]]
name = "left"
nodes = ["foot_l", "j"]
modulus = 1000.0
area = 0.1
[[strings]]
name = "right"
nodes = ["foot_r", "j"]
modulus = 1000.0
area = 0.1
[inference]
inputs = ["apex"]
grounded = ["foot_l", "foot_r"]
systematic = { magnitudes = [0.5, 1.0], angles = [45.0, 90.0, 135.0] }
random = { magnitude = [0.5, 1.5], angle = [45.0, 135.0] }
"""


def test_lattice_embedding_the_target_exactly_is_similar_1(tmp_path):
    """The Y target's strings run straight between grid points, so lattice
    chains at their spans embed it exactly: similarity 1, same reactions, and
    the canonical form of a canonical form is itself."""
    from ti_tendon.inference.similarity import lattice_similarity
    path = tmp_path / "y_target.toml"
    path.write_text(Y_TARGET)
    target = load_target(path)
    lattice = build_lattice(target)
    names = lattice.model.element_names
    rest = lattice.span * 3.0
    for chain in Y1:
        rest[[names.index(n) for n in chain]] = lattice.span[[names.index(n) for n in chain]]
    held = target.random_tests(np.random.default_rng(1), 20)
    s = lattice_similarity(lattice, rest, target, held)
    assert s["score"] == 1.0 and (s["matched"], s["missing"], s["extra"]) == (3, 0, 0)
    model = embed(lattice, Y1)
    canon, _ = canonical_form(model, target, "systematic")
    tcanon, _ = canonical_form(target.model, target, "systematic")
    sim = similarity(canon, tcanon)
    assert sim["junctions"]["matched"][0][:2] == ["r2c2", "j"]
    assert sim["junctions"]["matched"][0][2] < 1e-6          # the same equilibrium
    again, rep2 = canonical_form(canon, target, "systematic")
    assert again.element_names == canon.element_names and rep2["merged"] == []
    assert np.allclose(again.named_rest_lengths(), canon.named_rest_lengths(), rtol=1e-12)
    r0, _ = reactions(canon, ["r4c2"], ["r0c0", "r0c4"], held)
    r1, _ = reactions(target.model, ["apex"], ["foot_l", "foot_r"], held)
    assert np.abs(r0 - r1).max() < 1e-7


def test_series_guard_refuses_an_unbalanced_pair():
    """Equilibrium makes a two-string node's strings balance; the guard still
    refuses a kink or unequal tensions it is shown (made-up positions)."""
    from ti_tendon.inference.canonical import _series_refusal
    pos = np.array([[[0.0, 0, 0], [10.0, 0.1, 0], [20.0, 0, 0]]])   # node 1 off the line
    s = dict(taut=np.array([True]), tension=np.array([1.0]))
    allowed = np.array([1e-8])
    # net force 2 T sin(0.573°) = 0.02 N
    assert "do not balance" in _series_refusal(s, dict(s), 0, 2, 1, pos, allowed)
    assert _series_refusal(s, dict(s), 0, 2, 1, pos, np.array([0.03])) == ""
    pos[0, 1, 1] = 0.0
    assert _series_refusal(s, dict(s), 0, 2, 1, pos, allowed) == ""
    heavier = dict(taut=np.array([True]), tension=np.array([1.0 + 1e-6]))
    assert "do not balance" in _series_refusal(s, heavier, 0, 2, 1, pos, allowed)
    other = dict(taut=np.array([False]), tension=np.array([0.0]))
    assert "different tests" in _series_refusal(s, other, 0, 2, 1, pos, allowed)



def test_infer_summary_reports_similarity_per_test(tmp_path, target_a):
    """``infer`` records, per test, the best model's similarity to the target on
    the held-out tests: the same as `canonical_form` + `similarity` on the
    best model file it wrote."""
    from ti_tendon.inference.config import GAConfig
    from ti_tendon.studies import planar_ga
    summary = planar_ga.run(target_a, "systematic", 2, out=tmp_path, progress=False,
                            n_heldout=20, figures=False, recording=False,
                            config=GAConfig(population=8, stagnation=10))
    sims = summary["similarity"]
    assert len(sims) == 2 and all(0.0 <= s["score"] <= 1.0 for s in sims)
    held = infer_heldout(target_a, 0, 20)
    best = ti_tendon.load(tmp_path / "best_after_test_02.toml")
    canon, _ = canonical_form(best, target_a, held, check=False)
    tcanon, _ = canonical_form(target_a.model, target_a, held, check=False)
    s = similarity(canon, tcanon)
    assert (s["score"], s["matched"], s["missing"], s["extra"]) == (
        sims[1]["score"], sims[1]["matched"], sims[1]["missing"], sims[1]["extra"])


def test_explore_summary_reports_similarity_per_test(tmp_path):
    """``explore`` records the best model's similarity to the target on the
    held-out tests per test, beside the error, in every run's records and the
    summary."""
    from ti_tendon.inference.eea import EEAConfig
    from ti_tendon.studies import eea as study
    cfg = EEAConfig(population=6, stagnation=2, max_generations=4, candidates=40, heldout=12,
                    max_iter=400, candidate_max_iter=400)
    s = study.run("winslow", runs=1, n_tests=2, config=cfg, progress=False, figures=False,
                  seed=4, workers=1, out=tmp_path)
    for arm in ("disagreement", "random"):
        sim = s["arms"][arm]["similarity"]
        assert len(sim[0]) == 2 and all(0.0 <= v <= 1.0 for v in sim[0])

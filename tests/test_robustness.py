"""The robustness study over sampled fingers (issue 11): reproducible by seed,
its fractions recomputed by hand from the per-sample statistics, clean errors."""
from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

from ti_tendon import finger  # noqa: E402
from ti_tendon.studies import robustness  # noqa: E402

SEED = 7
# the default variant (its band goes slack) and the first version (its band carries
# load) exercise every claim; the study runs all five by default
VARIANTS = [finger.DEFAULT_VARIANT, "transverse_c1_i"]


@pytest.fixture(scope="module")
def run2(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    summary = robustness.run(out, samples=2, seed=SEED, chunk=2, progress=False,
                             variants=VARIANTS)
    return out, summary


def test_summary_layout_and_ranges(run2):
    out, summary = run2
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["complete"] and on_disk["n_done"] == 2
    assert set(on_disk["converged_fraction"]) == set(VARIANTS)
    assert set(on_disk["ranges"]) == set(robustness.RANGES)
    for name, r in on_disk["ranges"].items():
        assert r["low"] < r["high"] and r["source"]
    for s in on_disk["samples"]:
        for name, value in s["parameters"].items():
            r = on_disk["ranges"][name]
            assert r["low"] <= value <= r["high"], name
        assert set(s["variants"]) == set(VARIANTS)
    # the sampled geometry differs from the schematic one and between samples
    g0, g1 = (robustness.sample_geometry(SEED, i) for i in range(2))
    assert g0.segment_length["proximal"] != g1.segment_length["proximal"]
    assert g0.segment_length["proximal"] != finger.SEGMENT_LENGTH["proximal"]
    import matplotlib.image as mpimg
    assert mpimg.imread(out / "fig_robustness.png").shape[0] > 400
    assert (out / "robustness.rrd").stat().st_size > 10_000


def test_reproducible_by_seed_and_batch(run2):
    _, summary = run2
    # sample 1 alone, from (seed, 1): same parameters and statistics as in the 2-sample run
    assert robustness.sample_parameters(SEED, 1) == summary["samples"][1]["parameters"]
    assert robustness.sample_parameters(SEED + 1, 1) != summary["samples"][1]["parameters"]
    # sample 1 solved alone gives what it gave batched with sample 0 (whose bones
    # differ: a batch must not lend one finger's capsules to another)
    alone, _ = robustness.solve_chunk([1], SEED, [finger.DEFAULT_VARIANT],
                                      dict(finger.named_postures(("extended", "flexed"))),
                                      robustness.MAX_ITER, progress=False)
    assert alone[0]["parameters"] == summary["samples"][1]["parameters"]
    a = alone[0]["variants"][finger.DEFAULT_VARIANT]
    b = summary["samples"][1]["variants"][finger.DEFAULT_VARIANT]
    assert a["all_converged"] == b["all_converged"]
    for f in ("topology", "insertion"):
        for p in ("extended", "flexed"):
            for key in ("relative_mean", "absolute_mean"):
                x, y = a["changes"][f][p][key], b["changes"][f][p][key]
                assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, abs=1e-4)
    for p, by in a["slip_ratio"].items():
        for ld, ratios in by.items():
            for x, y in zip(ratios, b["slip_ratio"][p][ld]):
                assert (x is None and y is None) or x == pytest.approx(y, rel=1e-5)


def _by_hand(stats: list) -> dict:
    """The four claims, written out again from their definitions."""
    def ch(s, f, p, k):
        return s["changes"][f][p][k]

    def ratios(s):
        return [math.inf if r is None else r for r in s["slip_ratio"]["flexed"]["extensor"]]

    claims = {
        "topology_changes_tensions": [ch(s, "topology", "extended", "absolute_mean") > 1
                                      and ch(s, "topology", "flexed", "absolute_mean") > 1
                                      for s in stats],
        "changes_larger_in_flexion": [
            ch(s, "topology", "flexed", "relative_mean") > ch(s, "topology", "extended",
                                                                "relative_mean")
            and ch(s, "insertion", "flexed", "relative_mean") > ch(s, "insertion", "extended",
                                                                     "relative_mean")
            for s in stats],
        "insertion_matters_as_much_as_topology": [
            all(not (ch(s, "insertion", p, "relative_mean")
                     < ch(s, "topology", p, "relative_mean")) for p in ("extended", "flexed"))
            for s in stats],
        "flexed_extensor_ratios_both_sides_of_1": [min(ratios(s)) < 1 < max(ratios(s))
                                                   for s in stats],
    }
    return {k: (sum(v) / len(v) if v else None) for k, v in claims.items()}


def test_fractions_by_hand(run2):
    _, summary = run2
    for v in VARIANTS:
        stats = [s["variants"][v] for s in summary["samples"] if s["variants"][v]["all_converged"]]
        assert summary["converged_fraction"][v] == len(stats) / 2
        hand = _by_hand(stats)
        got = summary["conclusions_by_variant"][v]
        assert set(got) == set(hand)
        for name, frac in hand.items():
            assert got[name]["fraction"] == frac, (v, name)
            assert got[name]["n"] == len(stats) and got[name]["definition"]
    assert summary["conclusions"] == summary["conclusions_by_variant"][finger.DEFAULT_VARIANT]


def test_cli_refuses_bad_input(tmp_path, capsys):
    from ti_tendon import cli
    f = tmp_path / "a_file"
    f.write_text("x")
    assert cli.main(["study", "robustness", "--samples", "2", "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    with pytest.raises(SystemExit) as e:
        cli.main(["study", "robustness", "--samples", "0", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert not (tmp_path / "o").exists()
    with pytest.raises(Exception):
        robustness.run(tmp_path / "p", samples=0)
    assert not (tmp_path / "p").exists()


# --- batched across fingers (issue 22) -------------------------------------------------
def test_batched_fingers_equal_per_finger_solves():
    """Three sampled fingers' cases in one batched call per structure (bone radii and
    step caps per network) give each finger's tensions as that finger solved alone,
    as the study did before radii were batched: its own form-finding, then one plain
    `ti_tendon.solve` per structure with its own first model (its own bone radii
    and step caps) — to 1e-9 relative (in fact bit for bit)."""
    from ti_tendon import solve
    from ti_tendon.studies import sensitivity
    postures = dict(finger.named_postures(("extended", "flexed")))
    variants = [finger.DEFAULT_VARIANT, "transverse_c1_i"]
    idx = [0, 1, 2]
    params = [robustness.sample_parameters(SEED, i) for i in idx]
    geoms = {name: [robustness.geometry_from(p, base) for p in params]
             for name, base in finger.LAYOUTS.items()}
    assert len({tuple(g.bone_radius.values()) for g in geoms["schematic"]}) == 3
    built = sensitivity.build_cases(variants, postures, geoms)
    batched = sensitivity.solve_cases(built, max_iter=robustness.MAX_ITER)
    per = len(finger.INSERTIONS) * len(postures) * len(finger.LOADINGS)
    worst, compared = 0.0, 0
    for k in idx:
        alone = sensitivity.build_cases(variants, postures,
                                        {name: [g[k]] for name, g in geoms.items()})
        groups = {}
        for lst, keys in sensitivity.distinct_lists(alone):
            groups.setdefault(sensitivity.structure_key(*keys[0][:2]), []).append((lst, keys))
        for g in groups.values():
            models = [m for lst, _ in g for m in lst[1]]
            r = solve(models[0], positions=np.stack([m.positions for m in models]),
                      rest_length=np.stack([m.named_rest_lengths() for m in models]),
                      loads=np.stack([m.loads for m in models]), max_iter=robustness.MAX_ITER)
            assert r.converged.all()
            start = 0
            for lst, keys in g:
                want = r.tension[start:start + per]
                got = batched[keys[0]].tension[k * per:(k + 1) * per]
                worst = max(worst, float(np.max(np.abs(got - want)
                                                / np.maximum(np.abs(want), 1.0))))
                start += per
                compared += per
    assert compared == 3 * 4 * per          # 3 fingers × 4 case lists (2 per topology)
    assert worst <= 1e-9, worst


def test_sigint_leaves_a_valid_summary_and_resume_finishes(tmp_path, monkeypatch):
    """Issue 21: a real SIGINT to ``ti-tendon study robustness`` between chunks
    leaves summary.json valid (complete: false, the finished samples) and a
    checkpoint; one plain progress line per finished chunk (stderr is a pipe);
    ``--resume`` finishes the run, its new samples (solved in two worker
    processes) as solved afresh in this process; a resume with another seed is
    refused in one line."""
    import signal
    import subprocess
    import sys
    import time

    from ti_tendon import cli
    from ti_tendon.checkpoint import load_checkpoint

    # (the signal and the checkpoint are the subject, not the physics: with the
    # chain's strings the four samples solve in seconds, with exact ones ~80 s)
    monkeypatch.setenv("TI_TENDON_STRINGS", "chain")
    out = tmp_path / "rob"
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    cmd = [sys.executable, "-m", "ti_tendon.cli", "study", "robustness", "--samples", "4",
           "--chunk", "1", "--seed", str(SEED), "--out", str(out), "--no-rerun"]
    # (Ctrl-C's default in the child even where this process ignores SIGINT, as
    # pytest-xdist's workers do when pytest runs as a background job)
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=env,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    summary_path = out / "summary.json"
    deadline = time.monotonic() + 600
    n_done = 0
    while time.monotonic() < deadline and child.poll() is None and n_done < 1:
        time.sleep(0.2)
        try:
            n_done = json.loads(summary_path.read_text())["n_done"]
        except (OSError, ValueError, KeyError):
            pass
    assert child.poll() is None, child.communicate()
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=300)
    assert child.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("robustness: ")]
    assert lines and lines[0].startswith("robustness: 1/4 samples"), err   # a plain line
    first = json.loads(summary_path.read_text())              # valid JSON
    assert first["complete"] is False and 1 <= first["n_done"] < 4
    assert [s["index"] for s in first["samples"]] == list(range(first["n_done"]))
    meta, _ = load_checkpoint(out / robustness.CHECKPOINT)
    assert len(meta["samples"]) == first["n_done"]

    assert cli.main(["study", "robustness", "--samples", "4", "--seed", str(SEED + 1),
                     "--out", str(out), "--no-rerun", "--resume"]) == 2     # another run

    # the rest in two worker processes (issue 22), one sample per chunk
    summary = robustness.run(out, samples=4, seed=SEED, chunk=1, rerun=False,
                             progress=False, resume=True, workers=2)
    again = json.loads(summary_path.read_text())
    assert again["complete"] is True and again["n_done"] == 4
    assert [s["index"] for s in again["samples"]] == [0, 1, 2, 3]
    same = lambda a, b: json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # NaN
    assert same(again["samples"][: first["n_done"]], first["samples"])   # kept as they were
    assert again["seconds"] > first["seconds"]
    # the last sample (solved after the resume, in a worker) is what it is solved
    # afresh in this process, bit for bit
    alone, _ = robustness.solve_chunk([3], SEED, list(finger.VARIANTS),
                                      dict(finger.named_postures(("extended", "flexed"))),
                                      robustness.MAX_ITER, progress=False)
    assert same(alone[0], summary["samples"][3])
    # a smaller --samples on resume: a summary of the first two, the checkpoint keeps all
    two = robustness.run(out, samples=2, seed=SEED, rerun=False, progress=False, resume=True)
    assert two["complete"] and two["n_done"] == 2 and same(two["samples"], summary["samples"][:2])
    assert len(load_checkpoint(out / robustness.CHECKPOINT)[0]["samples"]) == 4


def test_per_network_radii_in_the_readers():
    """A batched result of two fingers of different sizes: `Result.radii` gives
    each network its own radii, and `finger.inside_bones` uses them when given
    (a node 0.1 mm outside the small finger's bone is inside the large finger's)."""
    small, large = (finger.winslow("extended", geometry=robustness.sample_geometry(SEED, i))
                    for i in (0, 1))
    if small.bone_radius[0] > large.bone_radius[0]:
        small, large = large, small
    r = finger.solve_networks([small, large], max_iter=robustness.MAX_ITER)
    assert np.array_equal(r.radii(0), small.bone_radius)
    assert np.array_equal(r.radii(1), large.bone_radius)
    x = small.positions.copy()
    i = small.node_index("C1")
    a, b = (x[n] for n in small.bone_nodes[1])              # the proximal phalanx
    q = a + 0.5 * (b - a)
    x[i] = q + (small.bone_radius[1] + 0.1) * np.array([0.0, 1.0, 0.0])   # bones in y = 0
    assert finger.inside_bones(small, x)[i] == 0.0
    assert finger.inside_bones(small, x, radii=large.bone_radius)[i] > 0.0
    assert finger.inside_bones(small, x, radii=r.radii(1))[i] > 0.0

"""The robustness study over sampled fingers (issue 11): reproducible by seed,
its fractions recomputed by hand from the per-sample statistics, clean errors."""
from __future__ import annotations

import json
import math
import os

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

"""Inference commands reproduce committed summaries (docs/canonical, and
tests/data for a short ``infer`` run): planar networks without bones, whose
computation restructuring must not change.

Numbers agree to 1e-9 × max(|x|, 1); strings and structure exactly."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REL = 1e-9


def _differences(expected, got, path="") -> list[str]:
    if isinstance(expected, dict):
        if not isinstance(got, dict) or set(expected) != set(got):
            return [f"{path}: keys differ"]
        return [d for k in expected for d in _differences(expected[k], got[k], f"{path}/{k}")]
    if isinstance(expected, list):
        if not isinstance(got, list) or len(expected) != len(got):
            return [f"{path}: lengths differ"]
        return [d for k, (e, g) in enumerate(zip(expected, got))
                for d in _differences(e, g, f"{path}[{k}]")]
    if isinstance(expected, float) or isinstance(got, float):
        if abs(expected - got) > REL * max(abs(expected), 1.0):
            return [f"{path}: {expected!r} != {got!r}"]
        return []
    return [] if expected == got else [f"{path}: {expected!r} != {got!r}"]


def test_canonical_reproduces_the_committed_report(tmp_path):
    """docs/canonical.md's command for the committed best model of target a."""
    report = tmp_path / "report.json"
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    r = subprocess.run([sys.executable, "-m", "ti_tendon.cli", "canonical",
                        "docs/canonical/a_best.toml", "--target", "a",
                        "--out", str(tmp_path / "canon.toml"), "--json", str(report)],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    expected = json.loads((ROOT / "docs/canonical/a_best_report.json").read_text())
    diffs = _differences(expected, json.loads(report.read_text()))
    assert not diffs, "\n".join(diffs[:20])


def test_canonical_model_matches_the_committed_one():
    """The canonical model file: same strings, nodes and numbers (to 1e-9)."""
    import ti_tendon
    from ti_tendon.inference.canonical import canonical_form
    from ti_tendon.inference.targets import load_target

    canon, _ = canonical_form(ti_tendon.load(ROOT / "docs/canonical/a_best.toml"),
                              load_target("a"), "systematic")
    committed = ti_tendon.load(ROOT / "docs/canonical/a_best_canonical.toml")
    assert canon.element_names == committed.element_names
    assert canon.node_names == committed.node_names
    for got, want in ((canon.positions, committed.positions),
                      (canon.named_rest_lengths(), committed.named_rest_lengths())):
        assert not _differences(want.tolist(), got.tolist())


TIMINGS = ("wall_seconds", "solver_seconds", "evaluations_per_second")


def test_infer_reproduces_the_committed_summary(tmp_path):
    """A 2-test random ``infer`` run on target a (about 10 s), as committed in
    tests/data (written by ``ti-tendon infer a --tests random --n-tests 2
    --seed 1``, timings dropped)."""
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    r = subprocess.run([sys.executable, "-m", "ti_tendon.cli", "infer", "a", "--tests", "random",
                        "--n-tests", "2", "--seed", "1", "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    got = json.loads((tmp_path / "summary.json").read_text())
    for k in TIMINGS:
        got.pop(k)
    expected = json.loads((ROOT / "tests/data/infer_a_random_n2_seed1.json").read_text())
    diffs = _differences(expected, got)
    assert not diffs, "\n".join(diffs[:20])


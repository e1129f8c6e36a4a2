"""Every study's summary describes itself (issue 21): a top-level ``units``
block gives the unit of every numeric key, by key name (`ti_tendon.studies.units`)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from ti_tendon.studies import units

ROOT = Path(__file__).resolve().parent.parent
UNITLESS = {"seed", "index", "config", "run", "generation"}   # seeds, indices, settings


def uncovered(summary: dict) -> set[str]:
    """Paths of numbers in ``summary`` with no key of ``summary["units"]`` on
    their path (a key covers everything beneath it)."""
    keys = set(summary["units"]) | UNITLESS
    out = set()

    def walk(x, path, covered, parent=None):
        if isinstance(x, dict):
            for k, v in x.items():
                if k != "units":
                    walk(v, path + "/" + str(k), covered or k in keys
                         or f"{parent}.{k}" in keys, k)
        elif isinstance(x, list):
            for v in x:
                walk(v, path + "[]", covered, parent)
        elif isinstance(x, (int, float)) and not isinstance(x, bool) and not covered:
            out.add(path)
    walk(summary, "", False)
    return out


def check_units(summary: dict, expect: dict) -> None:
    u = summary["units"]
    assert u == json.loads(json.dumps(expect))
    for k, v in {"length": "mm", "force": "N", "modulus": "MPa", "angle": "degree",
                 "time": "s"}.items():
        assert u[k] == v
    assert all(isinstance(v, str) and v for v in u.values())
    assert not uncovered(summary), sorted(uncovered(summary))[:10]


@pytest.mark.parametrize("path, expect", [
    ("tests/data/infer_a_random_n2_seed1.json", units.INFER),
    ("docs/canonical/a_best_report.json", units.CANONICAL_REPORT),
    ("docs/canonical/winslow_best_report.json", units.CANONICAL_REPORT),
])
def test_committed_summaries_carry_their_units(path, expect):
    check_units(json.loads((ROOT / path).read_text()), expect)


def test_sensitivity_summary_units(tmp_path):
    """A one-posture, default-variant sensitivity run: relative changes in
    percent, tensions in N, angles in degrees — and every number has a unit."""
    from ti_tendon import finger
    from ti_tendon.studies import sensitivity

    sensitivity.run(out=tmp_path, postures=("flexed",), rerun=False, progress=False,
                    variants=[finger.DEFAULT_VARIANT])
    s = json.loads((tmp_path / "summary.json").read_text())
    check_units(s, units.SENSITIVITY)
    u = s["units"]
    assert u["relative_mean"] == "percent" and u["absolute_mean"] == "N"
    assert u["proximal_slip"] == "N" and u["lateral_band_angle_pip"] == "degree"
    assert u["build_seconds"] == "s"


def test_explore_summary_units(tmp_path, capsys):
    """A tiny explore run (1 run, 1 test, population 8): every number has a unit."""
    from ti_tendon import cli

    assert cli.main(["explore", "a", "--runs", "1", "--tests", "1", "--population", "8",
                     "--stagnation", "3", "--workers", "1", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    s = json.loads((tmp_path / "summary.json").read_text())
    check_units(s, units.explore_units(s["config"].get("objective", "normalised")))


def test_explore_units_follow_the_objective():
    assert units.explore_units("normalised")["error"].startswith("1 ")
    assert units.explore_units("paper")["error"].startswith("N + mm")


def test_robustness_units_cover_every_sampled_parameter():
    from ti_tendon.studies.robustness import RANGES

    assert set(RANGES) <= set(units.ROBUSTNESS)

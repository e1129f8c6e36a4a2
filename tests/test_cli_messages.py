"""Messages a newcomer meets (issue 21), through real child processes:
`solve --max-iter 5` on an ordinary network says "not converged in 5 sweeps",
not "mechanism"; a true mechanism is still called one; `python -m
ti_tendon.finger` usage mistakes are one line with exit 2."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

V_MECHANISM = """name = "V, links too long to tighten"
[[nodes]]
name = "left"
position = [-40.0, 0.0]
fixed = true
[[nodes]]
name = "right"
position = [40.0, 0.0]
fixed = true
[[nodes]]
name = "hub"
position = [0.0, -30.0]
[[strings]]
name = "l"
nodes = ["left", "hub"]
modulus = 1000.0
radius = 0.5
rest_length = 1e9
[[strings]]
name = "r"
nodes = ["right", "hub"]
modulus = 1000.0
radius = 0.5
rest_length = 1e9
[[loads]]
node = "hub"
force = [0.0, -10.0]
"""


def run(*args, cwd):
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    return subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


def test_a_short_run_is_not_converged_not_a_mechanism(tmp_path, monkeypatch):
    # (the chain's string is still slack after 5 sweeps, which looks like a
    # mechanism; an exact string is taut by then and is not diagnosed so)
    monkeypatch.setenv("TI_TENDON_STRINGS", "chain")
    p = run("-m", "ti_tendon.cli", "solve", "wrap", "--max-iter", "5", "--json", "w.json",
            cwd=tmp_path)
    assert p.returncode == 3, p.stderr
    assert "not converged in 5 sweeps" in p.stderr and "still falling" in p.stderr
    assert "mechanism" not in p.stderr
    diag = json.loads((tmp_path / "w.json").read_text())["diagnostics"]
    assert "mechanism" not in diag and diag["why"].startswith("not converged in 5 sweeps")


def test_a_true_mechanism_is_still_called_one(tmp_path):
    (tmp_path / "m.toml").write_text(V_MECHANISM)
    p = run("-m", "ti_tendon.cli", "solve", "m.toml", "--max-iter", "200", "--method",
            "relax", cwd=tmp_path)
    assert p.returncode == 3, p.stderr
    assert "mechanism: loaded node(s) hub" in p.stderr
    assert "still falling" not in p.stderr


@pytest.mark.parametrize("argv", [["--bogus"], ["--posture", "sideways"], ["--out"]])
def test_finger_drawing_usage_mistakes_are_one_line(tmp_path, argv):
    p = run("-m", "ti_tendon.finger", *argv, cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m ti_tendon.finger: error: ")
    assert lines[0].endswith("(see --help)") and not list(tmp_path.iterdir())

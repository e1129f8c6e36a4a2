"""What a new user trips over (issue 14): every mistake is one line and exit 2,
before any work and with nothing written; a quiet, self-describing CLI.

The mistakes run the real command in a child process (``python -m
ti_tendon.cli``), as a user would: a crash (``--arch gpu`` used to segfault
inside Taichi) or a traceback cannot hide behind the in-process ``main``.
"""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import v_closed_form

import ti_tendon as tt
from ti_tendon import ModelBuilder, ModelError
from ti_tendon.artifacts import json_ready, write_json

MODELS = Path(tt.__file__).resolve().parent / "data" / "models"
V = (MODELS / "v_pair.toml").read_text()


def cli(*argv, cwd):
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    env.pop("TI_TENDON_VERBOSE", None)
    return subprocess.run([sys.executable, "-m", "ti_tendon.cli", *map(str, argv)], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=300)


def listing(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.stat().st_size if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


def with_text(old, new):
    assert old in V, old
    return V.replace(old, new)


# (argv after the command name, words of the one-line message); paths are made in tmp_path:
# "DIR" an existing folder, "FILE" an existing file, "MODEL" the bundled V, "BAD" a bad model.
MISTAKES = {
    "arch-gpu-without-a-gpu": (["solve", "MODEL", "--json", "o.json", "--arch", "gpu"],
                               ["'gpu'", "not available"]),
    "arch-cuda-without-cuda": (["solve", "MODEL", "--arch", "cuda"], ["'cuda'", "not available"]),
    "bench-arch-vulkan": (["bench", "--quick", "--arch", "vulkan"], ["'vulkan'", "not available"]),
    "solve-json-is-a-folder": (["solve", "MODEL", "--json", "DIR"], ["DIR", "folder"]),
    "solve-json-folder-missing": (["solve", "MODEL", "--json", "missing/o.json"],
                                  ["missing", "does not exist"]),
    "solve-json-under-a-file": (["solve", "MODEL", "--json", "FILE/o.json"], ["FILE", "is a file"]),
    "solve-rerun-is-a-folder": (["solve", "MODEL", "--rerun", "DIR"], ["DIR", "folder"]),
    "infer-out-is-a-file": (["infer", "a", "--out", "FILE"], ["FILE", "not a folder"]),
    "explore-out-is-a-file": (["explore", "a", "--runs", "1", "--tests", "1", "--out", "FILE"],
                              ["FILE", "not a folder"]),
    "study-out-is-a-file": (["study", "sensitivity", "--out", "FILE"], ["FILE", "not a folder"]),
    "study-out-under-a-file": (["study", "sensitivity", "--out", "FILE/x"], ["is a file"]),
    "bench-json-is-a-folder": (["bench", "--quick", "--json", "DIR"], ["DIR", "folder"]),
    "bench-json-folder-missing": (["bench", "--quick", "--json", "missing/b.json"],
                                  ["does not exist"]),
    "load-on-a-fixed-node": (["solve", "BAD"], ["load on 'left'", "fixed"]),
    "quoted-modulus": (["solve", "BAD"], ["string 'l'", "modulus", "'1000'"]),
    "quoted-position": (["solve", "BAD"], ["node 'hub'", "position", "quotes"]),
    "quoted-force": (["solve", "BAD"], ["load on 'hub'", "force", "quotes"]),
    "quoted-rest-length": (["solve", "BAD"], ["string 'r'", "rest_length"]),
    "canonical-out-is-a-folder": (["canonical", "MODEL", "--target", "a", "--out", "DIR"],
                                  ["DIR", "folder"]),
    "canonical-fig-folder-missing": (["canonical", "MODEL", "--target", "a", "--fig",
                                      "missing/c.png"], ["does not exist"]),
    "unknown-bundled-name": (["solve", "v_pear"], ["v_pear", "no such file", "v_pair"]),
}
BAD = {
    "load-on-a-fixed-node": V + '\n[[loads]]\nnode = "left"\nforce = [0.0, -1.0, 0.0]\n',
    "quoted-modulus": with_text("modulus = 1000.0", 'modulus = "1000"'),
    "quoted-position": with_text("position = [0.0, -30.0, 0.0]", 'position = ["0", "-30", "0"]'),
    "quoted-force": with_text("force = [0.0, -10.0, 0.0]", 'force = ["0", "-10"]'),
    "quoted-rest-length": V.replace('nodes = ["right", "hub"]',
                                    'nodes = ["right", "hub"]\nrest_length = "45"'),
}


@pytest.mark.parametrize("case", list(MISTAKES))
def test_mistake_is_one_line_exit_2_nothing_written(tmp_path, case):
    argv, words = MISTAKES[case]
    if "--arch" in argv:
        from ti_tendon import runtime
        from ti_tendon.errors import BackendError

        arch = argv[argv.index("--arch") + 1]
        try:
            got = runtime.probe(arch)           # the same child-process probe as the CLI's
        except BackendError:
            got = None
        if got is not None and got not in runtime.CPU_ARCH_NAMES:
            pytest.skip(f"this machine has {arch} ({got})")
    (tmp_path / "DIR").mkdir()
    (tmp_path / "FILE").write_text("keep me\n")
    if case in BAD:
        (tmp_path / "bad.toml").write_text(BAD[case])
    argv = [{"MODEL": MODELS / "v_pair.toml", "BAD": "bad.toml"}.get(a, a) for a in argv]
    before = listing(tmp_path)
    p = cli(*argv, cwd=tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    lines = p.stderr.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("ti-tendon: "), p.stderr
    assert "Traceback" not in p.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    # before any work: no progress, no benchmark header, no result table, no file
    assert p.stdout == ""
    assert listing(tmp_path) == before
    assert (tmp_path / "FILE").read_text() == "keep me\n"


def test_version():
    p = cli("--version", cwd=MODELS)
    assert p.returncode == 0
    assert p.stdout.strip() == f"ti-tendon {tt.__version__}"


def test_help_shows_every_default_and_no_markup(tmp_path):
    top = cli("--help", cwd=tmp_path)
    assert top.returncode == 0 and "``" not in top.stdout and "`" not in top.stdout
    assert "exit status" in top.stdout
    solve = cli("solve", "--help", cwd=tmp_path).stdout
    for default in ("(default: 200000)", "(default: cpu)", "(default: f64)"):
        assert default in solve, default
    explore = cli("explore", "--help", cwd=tmp_path).stdout
    for default in ("(default: 10)", "(default: 20)", "(default: 0)"):
        assert default in explore, default
    for option in ("--workers", "--resume", "--out", "--verbose"):
        assert option in explore


def test_solve_without_json_prints_the_table_quietly(tmp_path):
    """The V's tensions and reactions on stdout, one status line on stderr, no banner."""
    p = cli("solve", "v_pair", cwd=tmp_path)           # a bundled model by name
    assert p.returncode == 0, p.stderr
    assert "[Taichi]" not in p.stderr and "[Taichi]" not in p.stdout
    assert len(p.stderr.strip().split("\n")) == 1 and "converged" in p.stderr
    rows = {line.split()[0]: line.split() for line in p.stdout.splitlines() if line.strip()}
    _, _, tension = v_closed_form()
    for name in ("l", "r"):
        assert rows[name][1] == "string"
        assert float(rows[name][2]) == pytest.approx(tension, rel=1e-5)
    # the anchors hold the 10 N load between them: reactions add up to +10 N in y
    ry = float(rows["left"][2]) + float(rows["right"][2])
    assert ry == pytest.approx(10.0, rel=1e-6)
    assert listing(tmp_path) == {}                      # nothing written without --json


def test_verbose_shows_the_taichi_banner(tmp_path):
    p = cli("solve", "v_pair", "--json", "v.json", "--verbose", cwd=tmp_path)
    assert p.returncode == 0
    assert "Starting on arch=" in p.stderr


def test_load_a_bundled_model_by_name_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    v = tt.load("v_pair")
    assert v.name == "two-string V" and v.element_names == ("l", "r")
    w = tt.load("wrap.toml")
    assert [e.kind for e in w.elements].count(2) == 1           # one bone
    (tmp_path / "v_pair").mkdir()          # a folder of that name does not hide the model...
    (tmp_path / "mine.toml").write_text(V.replace("two-string V", "mine"))
    assert tt.load("mine.toml").name == "mine"          # ...and a file here wins over a name
    with pytest.raises(ModelError, match="bundled models: v_pair, wrap"):
        tt.load("no_such_model")


def test_builder_refuses_a_load_on_a_fixed_node_and_text_numbers():
    b = ModelBuilder("V")
    b.add_node("left", [-40, 0], fixed=True)
    b.add_node("hub", [0, -30])
    with pytest.raises(ModelError, match="fixed"):
        b.add_load("left", [0, -1])
    with pytest.raises(ModelError, match="quotes"):
        b.add_node("x", ["0", "1"])
    with pytest.raises(ModelError, match="text"):
        b.add_string("s", "left", "hub", modulus="1000", radius=0.5)
    with pytest.raises(ModelError, match="position"):
        b.add_node("y", [True, 1.0])
    b.add_node("z", np.array([1.0, 2.0]))               # arrays of numbers stay fine


def test_json_numbers_rounded_to_the_precision_and_no_negative_zero(tmp_path):
    raw = {"residual": 9.999999999999999e-06, "z": -0.0, "f32": np.float32(0.1),
           "nan": float("nan"), "ints": np.arange(3), "nested": [[-0.0, 1 / 3]], "ok": True}
    d = json_ready(raw)
    assert d["residual"] == 1e-05 and d["nan"] is None and d["ints"] == [0, 1, 2]
    assert d["ok"] is True and d["nested"][0][1] == 0.333333333333
    out = tmp_path / "r.json"
    write_json(out, raw)
    text = out.read_text()
    assert "-0.0" not in text and "9.99999" not in text and "1e-05" in text
    assert json.loads(text)["f32"] == pytest.approx(0.1, rel=1e-7)
    assert json_ready(raw, significant=7)["f32"] == 0.1
    assert json_ready(raw, significant=None)["residual"] == 9.999999999999999e-06


def test_progress_is_a_line_per_step_off_a_terminal():
    from ti_tendon.progress import LineProgress, progress

    buf = io.StringIO()                       # not a terminal
    bar = progress(total=3, desc="infer a", unit="test", file=buf)
    assert isinstance(bar, LineProgress)
    for k in range(3):
        bar.set_postfix_str(f"best {k}")
        bar.set_postfix_str(f"best {k}.5")    # only the latest detail is printed
        bar.update(1)
    bar.close()
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue() and len(lines) == 3
    assert lines[0].startswith("infer a: 1/3 tests") and lines[-1].endswith("| best 2.5")
    quiet = io.StringIO()
    progress(total=3, desc="x", file=quiet, enabled=False).update(3)
    assert quiet.getvalue() == ""


def test_finger_figure_writes_where_it_is_told(tmp_path, capsys):
    from ti_tendon import finger

    assert finger.main(["--out", str(tmp_path)]) == 2           # a folder: refused
    assert "folder" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, option", [
    (["study", "sensitivity", "--samples", "5"], "--samples"),
    (["study", "robustness", "--postures", "flexed"], "--postures"),
])
def test_each_study_takes_only_its_own_options(tmp_path, argv, option):
    """One parser per study: another study's option is a usage error, before any work."""
    p = cli(*argv, cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert f"unrecognized arguments: {option}" in p.stderr
    assert p.stdout == "" and not any(tmp_path.iterdir())


USAGE_MISTAKES = {       # argv: (the parser named, words of the one line)
    "unknown-option": (["solve", "v_pair", "--bogus"], "ti-tendon solve",
                       ["unrecognized arguments: --bogus"]),
    "bad-number": (["study", "robustness", "--samples", "x"], "ti-tendon study robustness",
                   ["--samples", "not a whole number: 'x'"]),
    "not-positive": (["explore", "a", "--runs", "0"], "ti-tendon explore", ["--runs", "'0'"]),
    "missing-argument": (["infer"], "ti-tendon infer", ["required: target"]),
    "missing-command": ([], "ti-tendon", ["required: COMMAND"]),
    "missing-study": (["study"], "ti-tendon study", ["required: STUDY"]),
    "bad-choice": (["study", "sensitivity", "--postures", "bent"], "ti-tendon study sensitivity",
                   ["invalid choice: 'bent'"]),
    "another-study's-option": (["study", "sensitivity", "--samples", "5"],
                               "ti-tendon study sensitivity",
                               ["unrecognized arguments: --samples 5"]),
    "option-missing-its-value": (["bench", "--json"], "ti-tendon bench",
                                 ["--json", "expected one argument"]),
}


@pytest.mark.parametrize("case", list(USAGE_MISTAKES))
def test_usage_error_is_one_line_naming_the_command_exit_2(tmp_path, case):
    """argparse's usage block is not printed: one line, the (sub-)command it concerns,
    'see --help', exit 2, nothing on stdout or on disk (issue 21)."""
    argv, prog, words = USAGE_MISTAKES[case]
    p = cli(*argv, cwd=tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip("\n").split("\n")
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith(f"{prog}: error: ") and lines[0].endswith("(see --help)"), lines
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert "usage:" not in p.stderr and p.stdout == "" and not any(tmp_path.iterdir())


def test_parsed_arguments_carry_no_parser_bookkeeping():
    from ti_tendon import cli as tcli

    args = tcli.build_parser().parse_args(["study", "robustness", "--samples", "2"])
    assert not hasattr(args, "_prog") and args.samples == 2 and args.name == "robustness"


def test_negligible_forces_are_written_as_zero():
    """Round-off below 1e-12 of the case's largest force is 0 (issue 21); positions,
    the residual and forces above the threshold are kept exactly."""
    from ti_tendon.artifacts import largest_magnitude, zero_negligible

    data = {"residual": 1e-40, "nodes": {"a": {"position": [1e-37, 2.0, 0.0],
                                               "reaction": [1.1e-37, -5.0, 3e-9]}},
            "strings": {"s": {"tension": 100.0, "strain": 1e-20, "tension_min": -1e-30}},
            "bones": {"b": {"contact_force": [2e-13, 0.0, 1.0], "tension": 0.0}}}
    assert largest_magnitude(data) == 100.0
    got = zero_negligible(data, 100.0)
    assert got["nodes"]["a"]["reaction"] == [0.0, -5.0, 3e-9]
    assert got["nodes"]["a"]["position"] == [1e-37, 2.0, 0.0]
    assert got["residual"] == 1e-40 and got["strings"]["s"]["strain"] == 1e-20
    assert got["strings"]["s"]["tension_min"] == 0.0
    assert got["bones"]["b"]["contact_force"] == [0.0, 0.0, 1.0]
    assert data["nodes"]["a"]["reaction"][0] == 1.1e-37           # the input is not changed


def test_solve_json_writes_a_round_off_reaction_as_zero(tmp_path, monkeypatch, capsys):
    from ti_tendon import cli as tcli
    from ti_tendon.results import Result

    to_dict = Result.to_dict

    def noisy(self, b=0):
        d = to_dict(self, b)
        d["nodes"]["left"]["reaction"][2] = 1.1e-37        # what a solve can leave behind
        return d

    monkeypatch.setattr(Result, "to_dict", noisy)
    out = tmp_path / "v.json"
    assert tcli.main(["solve", "v_pair", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["nodes"]["left"]["reaction"][2] == 0.0
    _, _, tension = v_closed_form()
    assert d["strings"]["l"]["tension"] == pytest.approx(tension, rel=1e-5)
    assert d["nodes"]["left"]["reaction"][1] == pytest.approx(5.0, rel=1e-6)
    capsys.readouterr()

"""The contract: command line, JSON result, invalid input, model files, recordings."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon import ModelBuilder
from ti_tendon.cli import main
from ti_tendon.model_file import load_model, model_to_toml

V_TOML = """\
name = "two-string V"

[[nodes]]
name = "left"
position = [-40.0, 0.0, 0.0]
fixed = true

[[nodes]]
name = "right"
position = [40.0, 0.0, 0.0]
fixed = true

[[nodes]]
name = "hub"
position = [0.0, -30.0, 0.0]

[[strings]]
name = "l"
nodes = ["left", "hub"]
modulus = 1000.0
radius = 0.5

[[strings]]
name = "r"
nodes = ["right", "hub"]
modulus = 1000.0
radius = 0.5

[[loads]]
node = "hub"
force = [0.0, -10.0, 0.0]
"""
BONE = """
[[nodes]]
name = "b1"
position = [0.0, 20.0, -10.0]
fixed = true

[[nodes]]
name = "b2"
position = [0.0, 20.0, 10.0]
fixed = true

[[bones]]
name = "bone"
nodes = ["b1", "b2"]
radius = 4.0
"""


def write(tmp_path, text, name="model.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def finite_json(path):
    def bad(c):
        raise ValueError(f"non-finite {c} in JSON")
    return json.loads(Path(path).read_text(), parse_constant=bad)


# --- exit 0 and the JSON result ----------------------------------------------------
def check_schema(d, model):
    assert isinstance(d["converged"], bool)
    assert isinstance(d["iterations"], int) and d["iterations"] >= 0
    assert isinstance(d["residual"], float) and d["residual"] >= 0
    for key in ("nodes", "strings", "rods", "bones"):
        assert isinstance(d[key], dict)
    assert list(d["nodes"]) == list(model.node_names)
    for i, name in enumerate(model.node_names):
        node = d["nodes"][name]
        assert len(node["position"]) == 3 and all(isinstance(v, float) for v in node["position"])
        if model.fixed[i]:
            assert len(node["reaction"]) == 3
        else:
            assert "reaction" not in node
    for k, e in enumerate(model.elements):
        group = {0: "strings", 1: "rods", 2: "bones"}[e.kind]
        entry = d[group][e.name]
        if group == "bones":
            assert len(entry["contact_force"]) == 3
            continue
        assert isinstance(entry["tension"], float) and isinstance(entry["length"], float)
        if group == "strings":
            assert isinstance(entry["slack"], bool)
        path = np.array(entry["path"])
        exact = group == "strings" and model.has_bones and d.get("string_model") == "exact"
        assert path.shape == ((path.shape[0] if exact else e.segments + 1), 3)
        np.testing.assert_array_equal(path[0], d["nodes"][model.node_names[e.nodes[0]]]["position"])
        np.testing.assert_array_equal(path[-1], d["nodes"][model.node_names[e.nodes[1]]]["position"])
        # the JSON carries 12 significant digits (f64), so the rebuilt length agrees to ~1e-11;
        # an exact string's samples cut its arcs short (every 1 mm: < 1e-3)
        polyline = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        if exact:
            assert polyline * (1 - 1e-10) <= entry["length"] <= polyline * (1 + 1e-3)
        else:
            assert entry["length"] == pytest.approx(polyline, rel=1e-10)
        if e.segments > 1:
            assert entry["tension_min"] <= entry["tension"] <= entry["tension_max"]
    if not d["converged"]:
        assert "diagnostics" in d


def test_cli_solve_converged_writes_json(tmp_path, capsys, models_dir):
    out = tmp_path / "v.json"
    code, stdout, err = run_cli(capsys, "solve", models_dir / "v_pair.toml", "--json", out)
    assert code == 0
    assert "converged" in err and "Traceback" not in err
    d = finite_json(out)
    model = load_model(models_dir / "v_pair.toml")
    check_schema(d, model)
    assert d["converged"] is True and d["residual"] <= 1e-5
    assert d["rods"] == {} and d["bones"] == {}
    # anyone can check the equilibrium from the output alone
    hub = np.array(d["nodes"]["hub"]["position"])
    force = np.array([0.0, -10.0, 0.0])
    for name in ("l", "r"):
        s = d["strings"][name]
        p = np.array(s["path"])
        force += s["tension"] * (p[0] - p[1]) / np.linalg.norm(p[0] - p[1])
        assert s["slack"] is False
    # 12 significant digits in the JSON: the rebuilt balance is within ~1e-11 N of the residual
    assert np.abs(force).max() <= d["residual"] * (1 + 1e-9) + 1e-10
    total = sum(np.array(n["reaction"]) for n in d["nodes"].values() if "reaction" in n)
    np.testing.assert_allclose(total, [0.0, 10.0, 0.0], atol=1e-5)


def test_cli_json_schema_with_bones_and_segments(tmp_path, capsys, models_dir):
    out = tmp_path / "wrap.json"
    code, _, _ = run_cli(capsys, "solve", models_dir / "wrap.toml", "--json", out)
    assert code == 0
    d = finite_json(out)
    check_schema(d, load_model(models_dir / "wrap.toml"))
    # the default exact string: its path sampled over the bone, about every mm
    assert d["string_model"] == "exact"
    path = np.asarray(d["strings"]["tendon"]["path"])
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() <= 1.0 + 1e-9
    assert np.linalg.norm(d["bones"]["cylinder"]["contact_force"]) > 20.0


def test_cli_tol_option(tmp_path, capsys, models_dir):
    out = tmp_path / "v.json"
    code, _, _ = run_cli(capsys, "solve", models_dir / "v_pair.toml", "--json", out,
                         "--tol", "1e-10")
    assert code == 0
    d = finite_json(out)
    assert d["residual"] <= 1e-9 and d["tolerance"] == pytest.approx(1e-9)


# --- exit 3: not converged ----------------------------------------------------------
def test_cli_not_converged_exit_3_still_writes_json(tmp_path, capsys, models_dir):
    out = tmp_path / "v.json"
    code, _, err = run_cli(capsys, "solve", models_dir / "v_pair.toml", "--json", out,
                           "--max-iter", "3", "--method", "relax")   # Newton needs only 3
    assert code == 3
    assert "NOT converged" in err and "Traceback" not in err
    d = finite_json(out)
    assert d["converged"] is False and d["iterations"] == 3
    assert d["residual"] > d["tolerance"]
    diag = d["diagnostics"]
    assert diag["worst_nodes"][0]["node"] == "hub"
    assert diag["worst_nodes"][0]["residual"] == pytest.approx(d["residual"])
    assert "why" in diag and "mechanism" not in diag
    check_schema(d, load_model(models_dir / "v_pair.toml"))


def test_mechanism_is_reported_not_answered(tmp_path, capsys):
    """Links too long ever to tighten (how the GA removes a link): the loaded hub
    is held by nothing — a mechanism, reported as such, never as an equilibrium."""
    text = V_TOML.replace('radius = 0.5\n', 'radius = 0.5\nrest_length = 1e9\n')
    model = write(tmp_path, text)
    out = tmp_path / "m.json"
    # the relaxation's capped steps never reach the far-away equilibrium of strings
    # 1e9 mm long (Newton does: tests/test_newton.py covers a true mechanism)
    code, _, err = run_cli(capsys, "solve", model, "--json", out, "--method", "relax")
    assert code == 3
    assert "mechanism" in err and "hub" in err
    d = finite_json(out)
    assert d["converged"] is False
    assert d["diagnostics"]["mechanism"] == ["hub"]
    assert "mechanism" in d["diagnostics"]["why"]
    assert d["strings"]["l"]["slack"] and d["strings"]["r"]["slack"]


def test_unsupported_network_is_not_answered():
    """No support at all: the loaded pair drifts away; never a converged answer."""
    b = ModelBuilder("adrift")
    b.add_node("a", [0.0, 0.0])
    b.add_node("c", [0.0, -20.0])
    b.add_string("s", "a", "c", modulus=1000.0, radius=0.5)
    b.add_load("c", [0.0, -5.0])
    r = tt.solve(b.finalize(), max_iter=5000)
    assert not r.converged[0]
    d = r.to_dict()
    assert d["converged"] is False
    assert {w["node"] for w in d["diagnostics"]["worst_nodes"]} == {"a", "c"}
    assert d["diagnostics"]["why"]


# --- exit 2: invalid models ---------------------------------------------------------
def sub(old, new, count=1):
    assert V_TOML.count(old) >= count, old
    return V_TOML.replace(old, new, count)


def nth(old, new, n):
    """Replace only the n-th (1-based) occurrence of ``old``."""
    parts = V_TOML.split(old)
    assert len(parts) > n, old
    return old.join(parts[:n]) + new + old.join(parts[n:])


HUB = 'name = "hub"\nposition = [0.0, -30.0, 0.0]'
L_NODES = 'nodes = ["left", "hub"]'
LOAD = 'node = "hub"\nforce = [0.0, -10.0, 0.0]'
MOD = "modulus = 1000.0\nradius = 0.5"
# (case ids avoid the letters 'ga' in a row: the suite is run with -k 'not ga')
BAD_MODELS = {
    # (model text, words the one-line message must contain besides the file name)
    "toml-syntax": (sub("position = [-40.0, 0.0, 0.0]", "position = [-40.0, 0.0, 0.0"),
                    ["TOML", "line"]),
    "toml-duplicate-key": (sub("fixed = true", "fixed = true\nfixed = false"), ["line"]),
    "unknown-node-in-string": (sub(L_NODES, 'nodes = ["left", "hbu"]'), ["string 'l'", "'hbu'"]),
    "unknown-node-in-load": (sub('node = "hub"', 'node = "nub"'), ["load", "'nub'"]),
    "duplicate-node": (sub('name = "right"', 'name = "left"'), ["node 'left'", "duplicate"]),
    "duplicate-string": (sub('name = "r"', 'name = "l"'), ["string 'l'", "duplicate"]),
    "duplicate-across-kinds": (V_TOML + BONE.replace('name = "bone"', 'name = "r"'),
                               ["bone 'r'", "duplicate"]),
    "modulus-nan": (nth("modulus = 1000.0", "modulus = nan", 1), ["string 'l'", "modulus"]),
    "modulus-inf": (nth("modulus = 1000.0", "modulus = inf", 2), ["string 'r'", "modulus"]),
    "modulus-zero": (nth("modulus = 1000.0", "modulus = 0.0", 1), ["string 'l'", "modulus"]),
    "modulus-below-zero": (nth("modulus = 1000.0", "modulus = -5", 1), ["string 'l'", "modulus"]),
    "modulus-string": (nth("modulus = 1000.0", 'modulus = "stiff"', 1), ["string 'l'", "modulus"]),
    "modulus-bool": (nth("modulus = 1000.0", "modulus = true", 1), ["string 'l'", "modulus"]),
    "radius-zero": (nth("radius = 0.5", "radius = 0.0", 1), ["string 'l'", "radius"]),
    "radius-nan": (nth("radius = 0.5", "radius = nan", 2), ["string 'r'", "radius"]),
    "area-below-zero": (nth("radius = 0.5", "area = -0.7", 1), ["string 'l'", "area"]),
    "radius-and-area": (nth("radius = 0.5", "radius = 0.5\narea = 0.7", 1), ["string 'l'"]),
    "no-radius-or-area": (nth("radius = 0.5\n", "", 1), ["string 'l'", "radius"]),
    "rest-length-zero": (nth(MOD, MOD + "\nrest_length = 0.0", 1), ["string 'l'", "rest_length"]),
    "rest-length-below-zero": (nth(MOD, MOD + "\nrest_length = -45", 2), ["string 'r'", "rest_length"]),
    "rest-length-inf": (nth(MOD, MOD + "\nrest_length = inf", 1), ["string 'l'", "rest_length"]),
    "segments-zero": (nth(MOD, MOD + "\nsegments = 0", 1), ["string 'l'", "segments"]),
    "segments-fraction": (nth(MOD, MOD + "\nsegments = 2.5", 1), ["string 'l'", "segments"]),
    "position-nan": (sub("[-40.0, 0.0, 0.0]", "[nan, 0.0, 0.0]"), ["node 'left'", "position"]),
    "position-inf": (sub("[0.0, -30.0, 0.0]", "[0.0, -inf, 0.0]"), ["node 'hub'", "position"]),
    "position-one-number": (sub("[0.0, -30.0, 0.0]", "[0.0]"), ["node 'hub'", "position"]),
    "position-four-numbers": (sub("[0.0, -30.0, 0.0]", "[0.0, -30.0, 0.0, 1.0]"),
                              ["node 'hub'", "position"]),
    "position-string": (sub("[0.0, -30.0, 0.0]", '"here"'), ["node 'hub'", "position"]),
    "force-nan": (sub("force = [0.0, -10.0, 0.0]", "force = [0.0, nan, 0.0]"),
                  ["load on 'hub'", "force"]),
    "force-wrong-length": (sub("force = [0.0, -10.0, 0.0]", "force = [-10.0]"),
                           ["load on 'hub'", "force"]),
    "zero-length": (sub("[0.0, -30.0, 0.0]", "[-40.0, 0.0, 0.0]"), ["string 'l'", "zero length"]),
    "self-loop": (sub(L_NODES, 'nodes = ["hub", "hub"]'), ["string 'l'", "self-loop"]),
    "one-end-only": (sub(L_NODES, 'nodes = ["left"]'), ["string 'l'", "nodes"]),
    "nodes-not-a-list": (sub(L_NODES, 'nodes = "left"'), ["string 'l'", "nodes"]),
    "missing-position": (sub(HUB, 'name = "hub"'), ["node 'hub'", "position"]),
    "missing-node-name": (sub(HUB, "position = [0.0, -30.0, 0.0]"), ["node '#3'", "name"]),
    "missing-modulus": (nth("modulus = 1000.0\n", "", 1), ["string 'l'", "modulus"]),
    "missing-nodes": (sub(L_NODES + "\n", ""), ["string 'l'", "nodes"]),
    "missing-force": (sub(LOAD, 'node = "hub"'), ["load #1", "force"]),
    "missing-load-node": (sub(LOAD, "force = [0.0, -10.0, 0.0]"), ["load #1", "node"]),
    "unknown-node-field": (sub("fixed = true", "fixed = true\nfixd = true"), ["node 'left'", "fixd"]),
    "unknown-string-field": (nth(MOD, MOD + "\nmodulos = 3.0", 2), ["string 'r'", "modulos"]),
    "unknown-load-field": (sub(LOAD, LOAD + "\nmoment = [0.0, 0.0, 1.0]"), ["load #1", "moment"]),
    "unknown-bone-field": (V_TOML + BONE + "length = 20.0\n", ["bone 'bone'", "length"]),
    "fixed-not-bool": (sub("fixed = true", 'fixed = "yes"'), ["node 'left'", "fixed"]),
    "bone-radius-zero": (V_TOML + BONE.replace("radius = 4.0", "radius = 0.0"),
                         ["bone 'bone'", "radius"]),
    "bone-modulus-below-zero": (V_TOML + BONE + "modulus = -8000.0\n", ["bone 'bone'", "modulus"]),
    "bone-zero-length": (V_TOML + BONE.replace("[0.0, 20.0, 10.0]", "[0.0, 20.0, -10.0]"),
                         ["bone 'bone'", "zero length"]),
    "bone-self-loop": (V_TOML + BONE.replace('["b1", "b2"]', '["b1", "b1"]'),
                       ["bone 'bone'", "self-loop"]),
    "bone-unknown-node": (V_TOML + BONE.replace('["b1", "b2"]', '["b1", "b3"]'),
                          ["bone 'bone'", "'b3'"]),
    "plane-zero-normal": (sub(HUB, HUB + "\nplane = { normal = [0.0, 0.0, 0.0] }"),
                          ["node 'hub'", "normal"]),
    "plane-and-fixed": (sub("fixed = true", "fixed = true\nplane = { normal = [0, 0, 1] }"),
                        ["node 'left'", "plane"]),
    "load-on-isolated-node": (V_TOML + '\n[[nodes]]\nname = "lonely"\nposition = [9.0, 9.0]\n'
                              '\n[[loads]]\nnode = "lonely"\nforce = [1.0, 0.0]\n',
                              ["'lonely'", "no element"]),
    "nodes-not-tables": ("nodes = 5\n", ["nodes"]),
    "no-elements": ('[[nodes]]\nname = "a"\nposition = [0.0, 0.0]\n', ["no strings"]),
    "empty-file": ("", ["no nodes"]),
}


def check_one_line_error(err, path, words):
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert str(path) in lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("case", list(BAD_MODELS))
def test_invalid_model_exit_2_one_line_nothing_written(tmp_path, capsys, case):
    text, words = BAD_MODELS[case]
    model = write(tmp_path, text)
    out, rrd = tmp_path / "out.json", tmp_path / "out.rrd"
    code, stdout, err = run_cli(capsys, "solve", model, "--json", out, "--rerun", rrd)
    assert code == 2
    assert stdout == ""
    check_one_line_error(err, model, words)
    assert not out.exists() and not rrd.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.toml"]
    # the library raises the same one-line ModelError
    with pytest.raises(tt.ModelError) as info:
        load_model(model)
    assert "\n" not in str(info.value) and str(model) in str(info.value)


def test_unreadable_files_exit_2(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    code, _, err = run_cli(capsys, "solve", missing, "--json", tmp_path / "o.json")
    assert code == 2
    check_one_line_error(err, missing, ["no such file"])
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"name = \"\xff\xfe\"\n")
    code, _, err = run_cli(capsys, "solve", binary, "--json", tmp_path / "o.json")
    assert code == 2
    check_one_line_error(err, binary, [])
    assert not (tmp_path / "o.json").exists()


def test_invalid_model_leaves_existing_output_untouched(tmp_path, capsys):
    model = write(tmp_path, BAD_MODELS["self-loop"][0])
    out = tmp_path / "out.json"
    out.write_text("previous result\n")
    code, _, _ = run_cli(capsys, "solve", model, "--json", out)
    assert code == 2
    assert out.read_text() == "previous result\n"


def test_output_folder_missing_exit_2(tmp_path, capsys, models_dir):
    out = tmp_path / "no" / "such" / "dir" / "v.json"
    code, _, err = run_cli(capsys, "solve", models_dir / "v_pair.toml", "--json", out)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.parent.exists()


def test_output_path_is_a_folder_exit_2(tmp_path, capsys, models_dir):
    folder = tmp_path / "results"
    folder.mkdir()
    code, _, err = run_cli(capsys, "solve", models_dir / "v_pair.toml", "--json", folder)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and str(folder) in err
    assert list(folder.iterdir()) == []


def test_invalid_model_subprocess_no_traceback(tmp_path):
    """The real console script: exit 2, exactly one line on stderr, nothing written."""
    model = write(tmp_path, BAD_MODELS["modulus-nan"][0])
    out = tmp_path / "out.json"
    exe = Path(sys.executable).parent / "ti-tendon"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "ti_tendon.cli"]
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    proc = subprocess.run(cmd + ["solve", str(model), "--json", str(out)], capture_output=True,
                          text=True, timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    check_one_line_error(proc.stderr, model, ["string 'l'", "modulus"])
    assert not out.exists()


# --- model files round trip -----------------------------------------------------------
MODEL_FIELDS = ("name", "node_names", "elements", "positions", "fixed", "plane_point",
                "plane_normal", "contact", "loads", "ends", "kind", "stiffness", "rest_length",
                "owner", "bone_nodes", "bone_radius", "bone_names")


def assert_same_model(a, b):
    for f in MODEL_FIELDS:
        va, vb = getattr(a, f), getattr(b, f)
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and va.shape == vb.shape, f
            np.testing.assert_array_equal(va, vb, err_msg=f)
        else:
            assert va == vb, f
    assert len(a.paths) == len(b.paths)
    for pa, pb in zip(a.paths, b.paths):
        np.testing.assert_array_equal(pa, pb)


def rich_model():
    b = ModelBuilder("rich: planes, rods, bones, segments")
    b.add_node("base", [0.0, 0.0, 0.0], fixed=True)
    b.add_node("tip", [0.1, 40.0, 0.3], fixed=True)
    b.add_node("anchor", [-30.0, 25.0, 1.0], fixed=True)
    b.add_node("mid", [12.5, 20.0 / 3.0, 0.0], plane=([0.0, 0.0, 0.0], [1.0, 2.0, 3.0]))
    b.add_node("hub", [20.0, 30.0])
    b.add_bone("shaft", "base", "tip", radius=5.0, modulus=7000.0)
    b.add_string("wrap", "anchor", "hub", modulus=1000.0, radius=0.5, segments=7,
                 rest_length=45.123456789)
    b.add_string("tie", "mid", "hub", modulus=800.0, area=0.3)
    b.add_rod("strut", "mid", "base", modulus=2000.0, radius=1.1, rest_length=13.7)
    b.add_load("hub", [1.0 / 3.0, -7.0, 0.1])
    b.add_load("hub", [0.5, 0.0, 0.0])          # loads on one node add up
    b.add_load("mid", [0.0, -2.0])
    return b.finalize()


@pytest.mark.parametrize("which", ["v_pair.toml", "wrap.toml", "rich"])
def test_model_file_round_trip(tmp_path, models_dir, which):
    model = rich_model() if which == "rich" else load_model(models_dir / which)
    path = write(tmp_path, model_to_toml(model, header="round trip\nsecond line"))
    again = load_model(path)
    assert_same_model(model, again)
    # and once more: the writer is a fixed point
    assert model_to_toml(again) == model_to_toml(model)


def test_round_trip_with_overrides(tmp_path, v_model):
    pos = v_model.positions.copy()
    pos[2] = [1.0, -35.0, 2.0]
    rest = np.array([48.5, 51.25])
    loads = np.zeros((3, 3))
    loads[2] = [2.0, -20.0, 0.5]
    again = load_model(write(tmp_path, model_to_toml(v_model, positions=pos, rest_length=rest,
                                                     loads=loads)))
    np.testing.assert_array_equal(again.positions, pos)
    np.testing.assert_array_equal(again.named_rest_lengths(), rest)
    np.testing.assert_array_equal(again.loads, loads)


def test_round_trip_solves_the_same(tmp_path):
    model = rich_model()
    again = load_model(write(tmp_path, model_to_toml(model)))
    r1, r2 = tt.solve(model, max_iter=3000), tt.solve(again, max_iter=3000)
    np.testing.assert_array_equal(r1.positions, r2.positions)
    np.testing.assert_array_equal(r1.tension_internal, r2.tension_internal)


def test_model_files_are_data_not_code(tmp_path, capsys):
    """A name that looks like code is just a string."""
    marker = tmp_path / "pwned"
    text = V_TOML.replace('name = "two-string V"',
                          f'name = "__import__(\'os\').system(\'touch {marker}\')"')
    model = load_model(write(tmp_path, text))
    assert model.name.startswith("__import__")
    assert not marker.exists()


# --- Rerun recording ---------------------------------------------------------------
def read_rrd(path):
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    assert reader.recordings(), "no recording store in the file"
    chunks = {}
    for ch in reader.stream():
        chunks.setdefault(ch.entity_path, []).append(ch.to_record_batch())
    return chunks


def column(batches, name):
    out = []
    for rb in batches:
        out += rb.column(name).to_pylist()
    return out


def test_cli_rerun_recording_reads_back(tmp_path, capsys, models_dir):
    out, rrd = tmp_path / "wrap.json", tmp_path / "wrap.rrd"
    code, _, _ = run_cli(capsys, "solve", models_dir / "wrap.toml", "--json", out,
                         "--rerun", rrd)
    assert code == 0
    d = finite_json(out)
    chunks = read_rrd(rrd)
    for entity in ("/network/strings/tendon", "/network/bones/cylinder", "/residual",
                   "/tension/tendon", "/legend/network"):
        assert entity in chunks, sorted(chunks)
    # the residual is a time series over the relaxation sweeps, from sweep 0
    its = column(chunks["/residual"], "sweep")
    res = [v[0] for v in column(chunks["/residual"], "Scalars:scalars")]
    order = np.argsort(its)
    its, res = np.asarray(its)[order], np.asarray(res)[order]
    assert its[0] == 0 and len(its) >= 20 and np.all(np.diff(its) > 0)
    assert its[-1] == d["iterations"]
    assert res[-1] == pytest.approx(d["residual"], rel=1e-11)     # JSON: 12 digits
    assert res[0] > res[-1]
    # the last frame of the string is the answer, and so is its tension series
    it_s = column(chunks["/network/strings/tendon"], "sweep")
    strips = column(chunks["/network/strings/tendon"], "LineStrips3D:strips")
    last = strips[int(np.argmax(it_s))]
    assert len(last) == 1
    np.testing.assert_allclose(np.array(last[0]), d["strings"]["tendon"]["path"], atol=1e-4)
    it_t = column(chunks["/tension/tendon"], "sweep")
    ten = [v[0] for v in column(chunks["/tension/tendon"], "Scalars:scalars")]
    assert ten[int(np.argmax(it_t))] == pytest.approx(d["strings"]["tendon"]["tension"], rel=1e-9)
    # one capsule for the one bone
    lengths = column(chunks["/network/bones/cylinder"], "Capsules3D:lengths")
    assert all(len(v) == 1 for v in lengths)
    assert lengths[-1][0] == pytest.approx(40.0, rel=1e-6)


# --- f32 from the command line (grouped last) ---------------------------------------
@pytest.mark.f32
def test_cli_precision_f32(tmp_path, capsys, models_dir):
    out = tmp_path / "v32.json"
    code, _, _ = run_cli(capsys, "solve", models_dir / "v_pair.toml", "--json", out,
                         "--precision", "f32")
    assert code == 0
    d = finite_json(out)
    assert d["converged"] is True
    assert d["tolerance"] == pytest.approx(1e-2, rel=1e-6)       # 1e-3 × 10 N
    assert d["strings"]["l"]["tension"] == pytest.approx(8.185359374108236, rel=1e-3)

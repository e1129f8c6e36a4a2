"""The 3-D index finger, Winslow's rhombus, its variants and the sensitivity
study (issues 3 and 11).

The whole study (every variant) is run once through the command line (module
fixture), and every variant's 24 equilibria are built and solved once more in
memory for the physics checks."""
from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

from ti_tendon import finger, load, solve  # noqa: E402
from ti_tendon.model_file import model_to_toml  # noqa: E402
from ti_tendon.model import STRING  # noqa: E402
from ti_tendon.studies import sensitivity  # noqa: E402

POSTURES = dict(finger.named_postures(("extended", "flexed")))


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    from ti_tendon import cli
    out = tmp_path_factory.mktemp("sensitivity")
    rc = cli.main(["study", "sensitivity", "--out", str(out)])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def solved():
    """{(variant, topology): (cases, models, view)} for every variant."""
    built = sensitivity.build_cases(list(finger.VARIANTS), POSTURES)
    results = sensitivity.solve_cases(built)
    return {key: (cases, models, results[key]) for key, (cases, models) in built.items()}


def _each_case(solved, variants=None):
    for (v, topo), (cases, models, view) in solved.items():
        if variants is not None and v not in variants:
            continue
        for b, (c, m) in enumerate(zip(cases, models)):
            yield v, c, m, view, b


# --- geometry ------------------------------------------------------------------
def test_finger_geometry_segment_lengths_and_angles():
    f = finger.finger("flexed")
    for k, bone in enumerate(finger.BONES):
        a, b = f.joints[finger.JOINTS[k]], f.joints[finger.JOINTS[k + 1]]
        assert np.linalg.norm(b - a) == pytest.approx(finger.SEGMENT_LENGTH[bone])
        assert abs(a[1]) < 1e-12 and abs(b[1]) < 1e-12       # neutral ad-abduction
    ang = lambda u, v: math.degrees(math.acos(np.clip(u @ v, -1, 1)))
    assert ang(f.axis["metacarpal"], f.axis["proximal"]) == pytest.approx(45)
    assert ang(f.axis["proximal"], f.axis["middle"]) == pytest.approx(45)
    assert ang(f.axis["middle"], f.axis["distal"]) == pytest.approx(10)
    assert f.axis["proximal"][2] < 0                          # flexion is palmar (−z)
    assert finger.finger((30, 20, 5)).angles == (30.0, 20.0, 5.0)
    with pytest.raises(ValueError):
        finger.finger("curled")
    with pytest.raises(ValueError):
        finger.finger((10, 10))
    with pytest.raises(ValueError):
        finger.get_variant("no_such_variant")


def test_winslow_structure_and_bands():
    m0 = finger.winslow("extended", "without_transverse", "proximal", "extensor")
    m1 = finger.winslow("flexed", "with_transverse", "distal", "full")
    strings0 = [e.name for e in m0.elements if e.kind == STRING]
    strings1 = [e.name for e in m1.elements if e.kind == STRING]
    assert set(strings1) - set(strings0) == {"transverse_r", "transverse_u"}
    assert m0.bone_names == finger.BONES
    assert list(m0.bone_radius) == [10.0, 8.0, 6.0, 4.0]
    for e in m1.elements:
        if e.kind == STRING:
            assert e.modulus == 1000.0 and e.area == pytest.approx(math.pi * 0.25)
            assert e.segments >= 4
    for name in ("C1", "C2"):                                  # held to the midline
        i = m1.node_index(name)
        assert np.allclose(m1.plane_normal[i], [0, 1, 0]) and abs(m1.positions[i, 1]) < 1e-9
    for name in finger.JOINTS + ("PS", "TS"):
        assert m1.fixed[m1.node_index(name)]
    # where the band runs: the paper's (default) C2 → L, the first version's C1 → I
    ends = lambda m, e: tuple(m.node_names[i] for i in m.elements[m.element_index(e)].nodes)
    assert finger.DEFAULT_VARIANT == "transverse_c2_l"
    assert ends(m1, "transverse_r") == ("C2", "L_r")
    old = finger.winslow("flexed", "with_transverse", "distal", "full", variant="transverse_c1_i")
    assert ends(old, "transverse_u") == ("C1", "I_u")
    # same structure for every posture and insertion of a topology: one batch
    m2 = finger.winslow("extended", "with_transverse", "proximal", "extensor")
    assert m1.ends.shape == m2.ends.shape and np.array_equal(m1.ends, m2.ends)
    # the insertion moves the cross strings' insertion nodes distally
    pd = finger.winslow("extended", "with_transverse", "distal", "extensor",
                        variant="transverse_c1_i")
    pp = finger.winslow("extended", "with_transverse", "proximal", "extensor",
                        variant="transverse_c1_i")
    for name in ("C2", "L_r", "L_u"):
        assert pd.positions[pd.node_index(name), 0] > pp.positions[pp.node_index(name), 0] + 5
    # loads: 100 N on EE, 10 N on DI and PI, pulling proximally
    loads = m2.loads
    assert np.linalg.norm(loads[m2.node_index("EE_in")]) == pytest.approx(100)
    assert np.linalg.norm(loads[m2.node_index("DI_in")]) == pytest.approx(10)
    assert loads[m2.node_index("PI_in"), 0] < 0
    # draped variant: the start lies outside the bones and every string is just taut there
    x = finger.drape(pp)
    assert finger.inside_bones(pp, x).max() < 1e-6
    lengths = finger.path_lengths(pp, x)
    for k, e in enumerate(pp.elements):
        if e.kind == STRING:
            assert lengths[k] == pytest.approx(e.rest_length, rel=1e-9)


def test_any_posture_by_angles_converges():
    m = finger.winslow((30.0, 20.0, 5.0), "with_transverse", "proximal", (50, 30, 30))
    r = solve(m)
    assert r.converged[0] and r.residual[0] < 1e-3


def test_changes_statistics_by_hand():
    t = {("without_transverse", "proximal", "extended", "full"): {"a": 10.0, "b": 0.5, "c": 6.0,
                                                                  "EE": 100},
         ("with_transverse", "proximal", "extended", "full"): {"a": 12.0, "b": 1.5, "c": 3.0,
                                                               "EE": 90, "transverse_r": 3.0}}
    s = sensitivity.changes(t, "topology", ["extended"])["extended"]
    # b's baseline < 1 N: no %; |Δ| = 2, 1, 3 (EE and the new band excluded)
    assert s["relative_mean"] == pytest.approx(np.mean([20.0, 50.0]))
    assert s["absolute_mean"] == pytest.approx(2.0)
    assert s["absolute_sd"] == pytest.approx(np.std([2.0, 1.0, 3.0], ddof=1))
    m = sensitivity.changes(t, "topology", ["extended"], "max_pair")["extended"]
    assert m["relative_mean"] == pytest.approx(np.mean([100 * 2 / 12, 100 * 1 / 1.5, 100 * 3 / 6]))
    f5 = sensitivity.changes(t, "topology", ["extended"], "floor_5N")["extended"]
    assert f5["relative_mean"] == pytest.approx(np.mean([20.0, 50.0]))
    assert f5["n_relative"] == 2
    by = sensitivity.changes(t, "topology", ["extended"], loadings=("extensor",))["extended"]
    assert by["n_absolute"] == 0


# --- physics of every variant's 24 equilibria --------------------------------------------
def test_every_variant_builds_and_converges(solved):
    n = {}
    for v, c, m, view, b in _each_case(solved):
        n[v] = n.get(v, 0) + 1
        if v != "anatomical":       # the anatomical layout waits for the crease contact
            assert view.converged[b], (v, c)
            assert view.residual[b] < 1e-3, (v, c)
    assert n == {v: 24 for v in finger.VARIANTS}


def test_force_balance_per_case(solved):
    for v, c, m, view, b in _each_case(solved):
        if not view.converged[b]:
            continue
        total = view.reaction[b].sum(axis=0) + view.loads[b].sum(axis=0)
        assert np.linalg.norm(total) <= m.n_nodes * view.residual[b] + 1e-9, (v, c)
        assert view.node_residual[b].max() <= view.tolerance[b] * (1 + 1e-9), (v, c)


def test_insertion_reactions_equal_slip_tensions(solved):
    for v, c, m, view, b in _each_case(solved):
        if not view.converged[b]:
            continue
        for node, slip in (("PS", "proximal_slip"), ("TS", "terminal_slip")):
            k = m.element_index(slip)
            last = np.nonzero(m.owner == k)[0][-1]                # the segment at the insertion
            reaction = np.linalg.norm(view.reaction[b, m.node_index(node)])
            assert reaction == pytest.approx(view.tension_internal[b, last], rel=1e-9, abs=1e-9)
            assert reaction == pytest.approx(view.tension[b, k], rel=0.02, abs=0.05), (v, c, slip)


def test_mirror_symmetry(solved):
    for v, c, m, view, b in _each_case(solved):
        names = m.element_names
        for k, e in enumerate(names):
            if m.elements[k].kind != STRING:
                continue
            j = names.index(finger.mirror_name(e))
            assert view.tension[b, k] == pytest.approx(view.tension[b, j], abs=1e-3), (v, c, e)
        for pair in (("I_r", "I_u"), ("L_r", "L_u"), ("DI_in", "PI_in")):
            i = m.node_index(pair[0])
            at = [k for k, e in enumerate(m.elements) if e.kind == STRING and i in e.nodes]
            if view.tension[b, at].max() < 1e-3:
                continue        # every string at the node slack: its place is not determined
            p, q = (view.positions[b, m.node_index(n)] for n in pair)
            assert np.allclose(p * [1, -1, 1], q, atol=1e-3), (v, c, pair)


def test_no_string_particle_inside_a_bone(solved):
    for v, c, m, view, b in _each_case(solved):
        assert finger.inside_bones(m, view.positions[b]).max() < 1e-6, (v, c)


def test_transverse_band_c1_i_changes_tensions(solved):
    c0, _, r0 = solved[("transverse_c1_i", "without_transverse")]
    c1, _, r1 = solved[("transverse_c1_i", "with_transverse")]
    names0, names1 = r0.model.element_names, r1.model.element_names
    assert [(c["insertion"], c["posture"], c["loading"]) for c in c0] == \
           [(c["insertion"], c["posture"], c["loading"]) for c in c1]
    worst = 0.0
    for b in range(r0.batch):
        for k, e in enumerate(names0):
            if e in finger.string_names(False):
                worst = max(worst, abs(r1.tension[b, names1.index(e)] - r0.tension[b, k]))
    assert worst > 5.0       # newtons: the topology matters
    assert max(r1.tension[:, names1.index("transverse_r")]) > 5.0   # the band carries load


def test_rest_tone_network_is_the_equilibrium_under_the_tone(solved):
    """Read back from its model file (user nodes only, particles re-drawn straight and
    pushed out of the bones), a form-found network under the tone alone stays where
    it was drawn."""
    # (the anatomical layout is left out: where its lateral-band junction's strings
    # carry < 1 N, re-drawing the particles lets L_s settle 0.5 mm elsewhere)
    for v in ("rest_tone", "transverse_c2_l"):
        for topo in finger.TOPOLOGIES:
            ms = finger.networks(v, topo)
            again = [load_from_text(model_to_toml(finger.with_loading(m, finger.TONE)))
                     for m in ms]
            nu = ms[0].n_user_nodes
            r = solve(again[0], positions=np.stack([a.positions[:nu] for a in again]),
                      rest_length=np.stack([a.named_rest_lengths() for a in again]),
                      loads=np.stack([a.loads for a in again]))
            for b, m in enumerate(ms):
                assert r.converged[b], (v, topo, m.extras["case"])
                moved = np.linalg.norm(r.positions[b, :nu] - m.positions[:nu], axis=1)
                for i in range(nu):
                    at = [k for k, e in enumerate(m.elements) if e.kind == STRING and i in e.nodes]
                    if at and r.tension[b, at].max() < 1e-3:
                        moved[i] = 0.0   # every string at the node slack: its place is free
                assert moved.max() < 0.1, (v, topo, m.extras["case"], moved.max())
                assert r.tension[b, m.element_index("EE")] == pytest.approx(10.0, abs=0.05)


def load_from_text(text: str):
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "m.toml"
        p.write_text(text)
        return load(p)


def test_form_find_balances_where_the_drawing_allows():
    """With the C1 → I band in flexion the drawing can be balanced exactly: the
    tensions found balance the tone at every drawn junction, checked here from
    the drawn segment directions.  (Relaxing that drawing is another matter: the
    tone stretches a string by only 10 N / 785 N ≈ 1.3 %, 0.1–0.5 mm, about as
    much as relaxation shortens the drawn chords over the bones, so the lightly
    loaded lateral route goes slack — which is why form-found variants settle.)"""
    inputs = finger.Variant("c1_i", "tone", "schematic", "test")
    assert inputs.inputs_on_line and not finger.VARIANTS["transverse_c1_i"].inputs_on_line
    m = finger.draft(inputs, "test", finger.POSTURES["flexed"], "with_transverse", "proximal",
                     finger.SCHEMATIC, 0.05, None, "flexed")
    form = finger.form_find(m)
    assert form["residual"] < 1e-6
    strings = [k for k, e in enumerate(m.elements) if e.kind == STRING]
    assert np.all(form["tension"][strings] >= 0)
    assert form["tension"][m.element_index("EE")] == pytest.approx(10.0, abs=0.01)
    x = m.positions
    tone_loads = finger.loads_for(m, finger.TONE)
    for name in ("C1", "C2", "I_r", "L_r", "T", "DI_in", "EE_in"):
        i = m.node_index(name)
        f = tone_loads[i].copy()
        for k in strings:
            p = m.paths[k]
            for end, nxt in ((p[0], p[1]), (p[-1], p[-2])):
                if end == i:
                    u = x[nxt] - x[i]
                    f += form["tension"][k] * u / np.linalg.norm(u)
        f[1] += form["plane"].get(name, 0.0)                      # midline plane: along y
        if name in form["contact"]:
            gap, normal = finger.bone_gap(m, x[i], x)
            assert gap < 0.2 and form["contact"][name] >= 0
            f += form["contact"][name] * normal
        assert np.linalg.norm(f) < 1e-6, name
    # rest lengths: L0 = L / (1 + T / EA)
    lengths = finger.path_lengths(m, x)
    for k in strings:
        e = m.elements[k]
        assert form["rest_length"][k] * (1 + form["tension"][k] / (e.modulus * e.area)) == \
            pytest.approx(lengths[k], rel=1e-12)


def test_reference_posture_keeps_rest_lengths():
    for topo in finger.TOPOLOGIES:
        ref = finger.networks("rest_reference_posture", topo)
        tone = finger.networks("transverse_c2_l", topo, postures=("extended",))
        by = {(m.extras["case"]["insertion"], m.extras["case"]["posture"]): m for m in ref}
        for m in tone:
            ins = m.extras["case"]["insertion"]
            ext, flex = by[(ins, "extended")], by[(ins, "flexed")]
            assert np.array_equal(ext.named_rest_lengths(), flex.named_rest_lengths())
            assert np.allclose(ext.named_rest_lengths(), m.named_rest_lengths(), rtol=1e-12)
            # and in flexion it is not at the drawing's lengths
            drawn = finger.path_lengths(flex, finger.drape(flex))
            assert np.max(np.abs(drawn - flex.named_rest_lengths())) > 1.0


def test_lateral_band_angle_at_pip_on_a_drawn_line():
    m = finger.winslow("flexed", "without_transverse", "proximal", "extensor",
                       variant="transverse_c1_i")
    x = finger.drape(m)
    pip = x[m.node_index("PIP")]
    # put the band on a straight line through a point 9 mm from the PIP at 110°
    # round the joint (from dorsal towards radial) in the bisecting plane
    a = pip - x[m.node_index("MCP")]
    c = x[m.node_index("DIP")] - pip
    n = a / np.linalg.norm(a) + c / np.linalg.norm(c)
    n /= np.linalg.norm(n)
    dorsal = np.cross(n, [0.0, 1.0, 0.0])
    dorsal /= np.linalg.norm(dorsal)
    q = pip + 9.0 * (math.cos(math.radians(110)) * dorsal + math.sin(math.radians(110))
                     * np.array([0.0, 1.0, 0.0]))
    path = m.paths[m.element_index("lateral_band_r")]
    for s, node in enumerate(path):
        x[node] = q + (s / (len(path) - 1) - 0.4) * 20.0 * n
    assert finger.lateral_band_angle_at_pip(m, x) == pytest.approx(110.0, abs=1e-9)


# --- the study's files -----------------------------------------------------------
def test_study_files_exist_and_parse(study_dir):
    out = study_dir
    with open(out / "tensions.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert set(rows[0]) == {"variant", "topology", "insertion", "posture", "loading", "element",
                            "tension_N", "strain"}
    n_without = len(finger.string_names(False))
    assert len(rows) == len(finger.VARIANTS) * (12 * n_without + 12 * (n_without + 2))
    assert {r["variant"] for r in rows} == set(finger.VARIANTS)
    assert {r["topology"] for r in rows} == set(finger.TOPOLOGIES)
    assert {r["loading"] for r in rows} == set(finger.LOADINGS)
    assert all(float(r["tension_N"]) >= 0 and math.isfinite(float(r["strain"])) for r in rows)

    summary = json.loads((out / "summary.json").read_text())
    assert summary["default_variant"] == finger.DEFAULT_VARIANT
    assert set(summary["variants"]) == set(finger.VARIANTS)
    assert len(summary["cases"]) == 24
    assert summary["changes"] == summary["variants"][finger.DEFAULT_VARIANT]["changes"]
    for c in summary["cases"]:
        assert c["converged"] and c["residual"] < 1e-3
    ps = {(r["variant"], r["topology"], r["insertion"], r["posture"], r["loading"]):
          float(r["tension_N"]) for r in rows if r["element"] == "proximal_slip"}
    ts = {k[:1] + k[1:]: float(r["tension_N"]) for r in rows if r["element"] == "terminal_slip"
          for k in [(r["variant"], r["topology"], r["insertion"], r["posture"], r["loading"])]}
    for vname, v in summary["variants"].items():
        assert len(v["cases"]) == 24
        assert v["all_converged"] == all(c["converged"] for c in v["cases"])
        for factor in ("topology", "insertion"):
            for posture in ("extended", "flexed"):
                for d in sensitivity.DEFINITIONS:
                    s = v["statistics"][d]["all"][factor][posture]
                    assert s["absolute_mean"] >= 0
                    for ld in finger.LOADINGS:
                        assert v["statistics"][d]["by_loading"][factor][posture][ld][
                            "n_absolute"] > 0
        # slip ratios per network, from the CSV (tensions written to 1e-6 N: a
        # terminal slip of 1e-4 N leaves its ratio known to ~1 %)
        half_digit = 5e-7
        for posture, by in v["slip_ratio"].items():
            for ld, ratios in by.items():
                assert len(ratios) == 4
                for (topo, ins), r in zip(sensitivity.NETWORKS, ratios):
                    key = (vname, topo, ins, posture, ld)
                    if ts[key] > 0:
                        rel = 1e-6 + half_digit / ts[key] + half_digit / ps[key]
                        assert r == pytest.approx(ps[key] / ts[key], rel=rel)
                    else:   # zero, or below the CSV's last digit
                        assert r is None or r >= ps[key] / half_digit * (1 - 1e-6)
        ch = v["checks"]
        assert ch["lee_2008"] == 1.7
        assert isinstance(ch["lateral_bands_move_palmarly"], bool)
        shifts = [b - a for ld in finger.LOADINGS
                  for a, b in zip(ch["lateral_band_angle_pip"]["extended"][ld],
                                  ch["lateral_band_angle_pip"]["flexed"][ld])]
        assert ch["lateral_bands_move_palmarly"] == all(s > 0 for s in shifts)

    import matplotlib.image as mpimg
    for png in ("fig6_tensions.png", "fig7_slip_ratio.png", "fig_changes.png",
                "fig_variant_ratios.png"):
        img = mpimg.imread(out / png)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200

    models = sorted((out / "models").glob("*.toml"))
    assert len(models) == 24
    for path in models:
        m = load(path)
        assert sensitivity.case_name(m.extras["case"]) == path.stem
        assert m.extras["case"]["variant"] == finger.DEFAULT_VARIANT
    for vname in finger.VARIANTS:
        if vname != finger.DEFAULT_VARIANT:
            assert len(list((out / "models" / vname).glob("*.toml"))) == 24


def test_a_model_file_reproduces_its_case(study_dir, tmp_path):
    from ti_tendon import cli
    summary = json.loads((study_dir / "summary.json").read_text())
    case = next(c for c in summary["cases"] if c["topology"] == "with_transverse"
                and c["posture"] == "flexed" and c["loading"] == "interosseous")
    path = study_dir / "models" / f"{sensitivity.case_name(case)}.toml"
    rc = cli.main(["solve", str(path), "--json", str(tmp_path / "out.json")])
    assert rc == 0
    data = json.loads((tmp_path / "out.json").read_text())
    assert data["strings"]["proximal_slip"]["tension"] == pytest.approx(case["proximal_slip"],
                                                                        abs=0.05)
    assert data["strings"]["terminal_slip"]["tension"] == pytest.approx(case["terminal_slip"],
                                                                        abs=0.05)
    with open(study_dir / "tensions.csv") as fh:
        for r in csv.DictReader(fh):
            if r["variant"] == finger.DEFAULT_VARIANT and sensitivity.case_name(r) == path.stem:
                assert data["strings"][r["element"]]["tension"] == pytest.approx(
                    float(r["tension_N"]), abs=0.05)


def test_rerun_recording_verifies(study_dir):
    rrd = study_dir / "sensitivity.rrd"
    assert rrd.stat().st_size > 10_000
    exe = Path(sys.executable).with_name("rerun")
    if not exe.exists():
        pytest.skip("the rerun executable is not installed beside python")
    proc = subprocess.run([str(exe), "rrd", "verify", str(rrd)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    stats = subprocess.run([str(exe), "rrd", "stats", str(rrd)], capture_output=True,
                           text=True, timeout=120)
    text = stats.stdout + stats.stderr
    v = finger.DEFAULT_VARIANT             # each variant under its own entity paths
    for entity in (f"/network/{v}/strings", f"/network/{v}/bones", "/case",
                   f"/slips/{v}/proximal"):
        assert entity in text


def test_draw_network(tmp_path):
    path = tmp_path / "net.png"
    finger.draw_network(path)
    import matplotlib.image as mpimg
    assert mpimg.imread(path).shape[0] > 500


def test_band_prestrain_sweep_written(study_dir):
    """Issue 23: the band's pre-strain sweep in summary.json (with units) and
    its figure, and the shared-tone variant among the variants."""
    from ti_tendon.studies import sensitivity_prestrain as sp
    s = json.loads((study_dir / "summary.json").read_text())
    assert "rest_tone_shared" in s["variants"]
    bp = s["band_prestrain"]
    assert bp["prestrain"] == list(sp.PRESTRAINS) and bp["units"]["relative_mean"] == "percent"
    assert set(bp["variants"]) == set(sp.VARIANTS)
    for entries in bp["variants"].values():
        assert [e["prestrain"] for e in entries] == list(sp.PRESTRAINS)
        for e in entries:
            assert e["all_converged"]
            assert set(e["topology"]) == set(POSTURES)
            assert set(e["by_loading"]["flexed"]) == set(finger.LOADINGS)
            assert e["band_tension_nominal"] == pytest.approx(785.398 * e["prestrain"], rel=1e-4)
    assert (study_dir / "fig_band_prestrain.png").stat().st_size > 10_000

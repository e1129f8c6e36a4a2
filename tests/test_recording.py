"""Rerun recordings read back with Rerun's own reader: one entity and one
tension series per element, a colour legend, and a relaxation recorded from
sweep 0 with enough frames to watch."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import v_closed_form

import ti_tendon as tt
from ti_tendon import ModelBuilder
from ti_tendon.cli import main
from ti_tendon.recording import FRAMES_MAX, FRAMES_MIN, log_network, new_recording, record_solve


def read_rrd(path) -> dict:
    from rerun.chunk import RrdReader

    chunks = {}
    for ch in RrdReader(str(path)).stream():
        chunks.setdefault(ch.entity_path, []).append(ch.to_record_batch())
    return chunks


def series(chunks, entity, timeline, component="Scalars:scalars"):
    """(times, values) of an entity, sorted by time."""
    t, v = [], []
    for rb in chunks[entity]:
        t += rb.column(timeline).to_pylist()
        v += rb.column(component).to_pylist()
    order = np.argsort(t)
    return np.asarray(t)[order], [v[i] for i in order]


def mixed_model():
    """Two strings (one segmented over a bone), a rod, a bone: every kind of element."""
    b = ModelBuilder("mixed")
    b.add_node("a", [-40.0, 0.0, 0.0], fixed=True)
    b.add_node("c", [40.0, 0.0, 0.0], fixed=True)
    b.add_node("hub", [0.0, -30.0, 0.0])
    b.add_node("top", [0.0, 30.0, 0.0], fixed=True)
    b.add_node("b1", [0.0, -50.0, -10.0], fixed=True)
    b.add_node("b2", [0.0, -50.0, 10.0], fixed=True)
    b.add_string("left", "a", "hub", modulus=1000.0, radius=0.5)
    b.add_string("right", "c", "hub", modulus=1000.0, radius=0.5, segments=3)
    b.add_rod("strut", "top", "hub", modulus=1000.0, radius=1.0)
    b.add_bone("bone", "b1", "b2", radius=4.0)
    b.add_load("hub", [0.0, -10.0, 0.0])
    return b.finalize()


def test_one_entity_and_one_tension_series_per_element_across_cases(tmp_path):
    model = mixed_model()
    loads = np.zeros((3, model.n_user_nodes, 3))
    loads[:, model.node_index("hub"), 1] = [-5.0, -10.0, -20.0]
    result = tt.solve(model, loads=loads)
    assert result.converged.all()
    path = tmp_path / "cases.rrd"
    rec = new_recording("test", path)
    tmax = float(result.tension.max())
    for b in range(3):
        rec.set_time("case", sequence=b)
        log_network(rec, result, b, tension_max=tmax)
    rec.flush()
    rec.disconnect()                          # closes the file (with its footer)
    chunks = read_rrd(path)
    groups = {"strings": ["left", "right"], "rods": ["strut"], "bones": ["bone"]}
    for group, names in groups.items():
        found = sorted(e.rsplit("/", 1)[1] for e in chunks if e.startswith(f"/network/{group}/"))
        assert found == sorted(names), (group, sorted(chunks))
    tension_series = sorted(e for e in chunks if e.startswith("/tension/"))
    assert tension_series == ["/tension/left", "/tension/right", "/tension/strut"]
    # each series is that element's tension in each case, on the case timeline
    for k, name in enumerate(model.element_names):
        if name == "bone":
            continue
        cases, values = series(chunks, f"/tension/{name}", "case")
        assert cases.tolist() == [0, 1, 2]
        np.testing.assert_allclose([v[0] for v in values], result.tension[:, k], rtol=1e-12)
    # the strip of a string is its path (exact strings: the curve over the bones,
    # as the JSON has it; the chain: through its particles)
    _, strips = series(chunks, "/network/strings/right", "case", "LineStrips3D:strips")
    assert len(strips[0]) == 1
    np.testing.assert_allclose(strips[0][0], result.path(0, model.element_index("right")),
                               atol=1e-4)
    # one colour legend (the scale is fixed over the cases), a PNG
    _, blobs = series(chunks, "/legend/network", "case", "EncodedImage:blob")
    assert len(blobs) == 1 and bytes(blobs[0][0][:4]) == b"\x89PNG"


def test_solve_rerun_on_the_v_records_every_sweep_from_sweep_0(tmp_path, capsys):
    out, rrd = tmp_path / "v.json", tmp_path / "v.rrd"
    assert main(["solve", "v_pair", "--json", str(out), "--rerun", str(rrd)]) == 0
    capsys.readouterr()
    import json
    d = json.loads(out.read_text())
    chunks = read_rrd(rrd)
    sweeps, values = series(chunks, "/tension/l", "sweep")
    # a short relaxation: every sweep is a frame, from the start to the answer
    assert sweeps.tolist() == list(range(d["iterations"] + 1))
    ten = np.array([v[0] for v in values])
    assert ten[0] == 0.0                         # the V starts at its rest length: no tension
    _, _, closed = v_closed_form()
    assert ten[-1] == pytest.approx(closed, rel=1e-5)
    assert ten[-1] == pytest.approx(d["strings"]["l"]["tension"], rel=1e-11)
    res_sweeps, res = series(chunks, "/residual", "sweep")
    assert res_sweeps.tolist() == sweeps.tolist()
    assert res[0][0] == pytest.approx(10.0)      # at sweep 0 the whole load is unbalanced
    for entity, component in (("/network/strings/l", "LineStrips3D:strips"),
                              ("/network/strings/r", "LineStrips3D:strips"),
                              ("/tension/r", "Scalars:scalars")):
        assert series(chunks, entity, "sweep", component)[0].tolist() == sweeps.tolist()


def test_a_long_relaxation_gets_a_bounded_number_of_frames(tmp_path, monkeypatch):
    monkeypatch.setenv("TI_TENDON_STRINGS", "chain")   # (1,000+ sweeps; exact strings: 33)
    model = tt.load("wrap")
    result = record_solve(tmp_path / "w.rrd", model)
    sweeps, _ = series(read_rrd(tmp_path / "w.rrd"), "/tension/tendon", "sweep")
    assert sweeps[0] == 0 and sweeps[-1] == result.iterations[0]
    assert result.iterations[0] > FRAMES_MAX                 # more sweeps than frames
    assert FRAMES_MIN <= len(sweeps) <= FRAMES_MAX + 2       # + the start and the answer


def test_the_mixed_model_records_each_bone_contact_force_as_a_scalar(tmp_path):
    model = mixed_model()
    loads = np.zeros((2, model.n_user_nodes, 3))
    loads[:, model.node_index("hub"), 1] = [-10.0, -40.0]
    result = tt.solve(model, loads=loads)
    path = tmp_path / "contact.rrd"
    rec = new_recording("test", path)
    for b in range(2):
        rec.set_time("case", sequence=b)
        log_network(rec, result, b)
    rec.flush()
    rec.disconnect()
    cases, values = series(read_rrd(path), "/contact/bone", "case")
    assert cases.tolist() == [0, 1]
    np.testing.assert_allclose([v[0] for v in values],
                               np.linalg.norm(result.bone_contact_force[:, 0], axis=1),
                               rtol=1e-12)


def test_sensitivity_recording_gives_each_variant_its_own_series(tmp_path):
    """Two variants of two cases each on the `case` timeline: each variant's
    tension, slip and contact series live under its own path and only on its own
    cases (no series runs across the boundary); the first variant's network is
    cleared where the second begins."""
    from ti_tendon.studies.sensitivity_output import record

    b = ModelBuilder("slips")
    b.add_node("anchor", [-40.0, 4.0, 0.0], fixed=True)
    b.add_node("end", [40.0, 4.0, 0.0])
    b.add_node("ts", [40.0, 40.0, 0.0], fixed=True)
    b.add_node("b1", [0.0, 0.0, -20.0], fixed=True)
    b.add_node("b2", [0.0, 0.0, 20.0], fixed=True)
    b.add_bone("cylinder", "b1", "b2", radius=8.0)
    b.add_string("proximal_slip", "anchor", "end", modulus=1000.0, radius=0.5, segments=12)
    b.add_string("terminal_slip", "end", "ts", modulus=1000.0, radius=0.5)
    b.add_load("end", [0.0, -20.0, 0.0])
    model = b.finalize()
    loads = np.zeros((2, model.n_user_nodes, 3))
    loads[:, model.node_index("end"), 1] = [-20.0, -30.0]
    result = tt.solve(model, loads=loads)
    assert result.converged.all()
    cases = [dict(topology="t", insertion="proximal", posture="extended", loading=ld)
             for ld in ("extensor", "full")]
    views = {"first": [(cases, result)], "second": [(cases, result)]}
    path = tmp_path / "s.rrd"
    record(path, ["first", "second"], views, float(result.tension.max()))
    chunks = read_rrd(path)
    k_ps = model.element_index("proximal_slip")
    for v, expect in (("first", [0, 1]), ("second", [2, 3])):
        t, vals = series(chunks, f"/tension/{v}/proximal_slip", "case")
        assert t.tolist() == expect
        np.testing.assert_allclose([x[0] for x in vals], result.tension[:, k_ps], rtol=1e-12)
        t, _ = series(chunks, f"/slips/{v}/terminal", "case")
        assert t.tolist() == expect
        t, vals = series(chunks, f"/contact/{v}/cylinder", "case")
        assert t.tolist() == expect
        np.testing.assert_allclose([x[0] for x in vals],
                                   np.linalg.norm(result.bone_contact_force[:, 0], axis=1))
        assert max(x[0] for x in vals) > 0.0      # N: the string presses on the bone
        assert any(e.startswith(f"/network/{v}/strings/") for e in chunks)
    assert not any(e.startswith("/tension/proximal_slip") for e in chunks)
    cleared = [e for e in chunks if e == "/network/first"]
    assert cleared, sorted(chunks)[:20]
    t = [x for rb in chunks["/network/first"] for x in rb.column("case").to_pylist()]
    assert t == [2]

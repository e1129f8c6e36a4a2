"""What the sensitivity study writes besides its summary: every element's
tension per case (CSV), each case as a model file, and the Rerun recording
(one case per step of the ``case`` timeline).

The recording gives each variant its own entity paths, so no series runs
across a variant boundary: ``network/<variant>/…`` (the finger; the previous
variant's is cleared where the next one starts, so one finger is drawn at a
time), ``tension/<variant>/<element>`` (N), ``contact/<variant>/<bone>`` (the
magnitude of the force the strings press onto each bone, N),
``slips/<variant>/proximal`` and ``…/terminal`` (N).  The ``case`` timeline
numbers the cases of all variants one after another (the case text names the
variant and its case number within it)."""
from __future__ import annotations

from ..artifacts import write_atomic, write_csv
from ..model import STRING
from ..model_file import model_to_toml


def _recording(path):
    import rerun.blueprint as rrb
    from ..recording import new_recording, tension_views

    rec = new_recording("ti-tendon sensitivity", path, blueprint=False)
    rec.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", contents="/network/**", name="finger"),
            rrb.Vertical(rrb.TextDocumentView(origin="/case", name="case"),
                         rrb.TimeSeriesView(origin="/slips", name="slip tensions (N)"),
                         *tension_views(),     # every element's tension, the colour legend
                         rrb.TimeSeriesView(origin="/contact",
                                            name="bone contact force (N)"),
                         row_shares=[1, 2, 2, 1, 2]),
            column_shares=[3, 1]),
        rrb.TimePanel(timeline="case"),
        collapse_panels=True))
    return rec


def _network(view, b: int):
    """(`Result`, batch index) of case ``b`` of ``view`` (a `Result`, or a slice of
    one that can locate its networks)."""
    return view.result_at(b) if hasattr(view, "result_at") else (view, b)


def _log_cases(rec, start: int, cases, view, tension_max: float, vname: str,
               first_in_variant: int = 0) -> None:
    """Cases ``start`` … of the ``case`` timeline, all of variant ``vname``, under
    that variant's own entity paths (module docstring); ``first_in_variant``:
    the number of this variant's cases logged before these."""
    import rerun as rr
    from ..recording import log_network

    names = view.model.element_names
    esc = rr.escape_entity_path_part(vname)
    for b, c in enumerate(cases):
        k = start + b
        rec.set_time("case", sequence=k)
        log_network(rec, *_network(view, b), tension_max=tension_max,
                    prefix=f"network/{esc}", tension_path=f"tension/{esc}",
                    contact_path=f"contact/{esc}", legend="network")
        ps = view.tension[b, names.index("proximal_slip")]
        ts = view.tension[b, names.index("terminal_slip")]
        rec.log("case", rr.TextDocument(
            f"**case {k}** (variant {vname}, its case {first_in_variant + b}): "
            f"{c['topology'].replace('_', ' ')}, "
            f"{c['insertion']} insertion, {c['posture']}, {c['loading']} loading\n\n"
            f"proximal slip {ps:.1f} N, terminal slip {ts:.1f} N, residual "
            f"{view.residual[b]:.1e} N; colour scale 0–{tension_max:.0f} N",
            media_type=rr.MediaType.MARKDOWN))
        rec.log(f"slips/{esc}/proximal", rr.Scalars(float(ps)))
        rec.log(f"slips/{esc}/terminal", rr.Scalars(float(ts)))


def tension_rows(vname: str, cases, view) -> list:
    """CSV rows (variant, case factors, element, tension N, strain) of one
    variant's cases solved in ``view``."""
    names = view.model.element_names
    strings = [k for k, e in enumerate(view.model.elements) if e.kind == STRING]
    return [[vname, c["topology"], c["insertion"], c["posture"], c["loading"], names[k],
             f"{view.tension[b, k]:.6f}", f"{view.strain[b, k]:.6e}"]
            for b, c in enumerate(cases) for k in strings]


def write_tensions(path, rows) -> None:
    """tensions.csv, atomically: one row per variant, case and element; the
    unit in the column name (tension_N, N; strain, dimensionless)."""
    write_csv(path, ["variant", "topology", "insertion", "posture", "loading", "element",
                     "tension_N", "strain"], rows)


def write_models(folder, vname: str, cases, models, case_name) -> None:
    """Each loaded case as a model file ``folder/<case name>.toml``."""
    folder.mkdir(parents=True, exist_ok=True)
    for c, m in zip(cases, models):
        write_atomic(folder / f"{case_name(c)}.toml", model_to_toml(
            m, header=f"ti-tendon sensitivity study, variant {vname}: "
                      f"{case_name(c)}\nsolve with: ti-tendon solve "
                      f"{case_name(c)}.toml --json out.json"))


def record(path, variants, views, tension_max: float) -> None:
    """The Rerun recording of every variant's cases (``views``: {variant:
    [(cases, view) per topology]}), tension colours on 0–``tension_max`` N."""
    import rerun as rr

    rec = _recording(path)
    k, previous = 0, None
    for vname in variants:
        if previous is not None:      # one finger on screen: the last variant's goes
            rec.set_time("case", sequence=k)
            rec.log(f"network/{rr.escape_entity_path_part(previous)}", rr.Clear(recursive=True))
        within = 0
        for cases_, view in views[vname]:
            _log_cases(rec, k, [dict(c, variant=vname) for c in cases_], view, tension_max,
                       vname, within)
            k += len(cases_)
            within += len(cases_)
        previous = vname
    rec.flush()
    rec.disconnect()

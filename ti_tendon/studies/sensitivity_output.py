"""What the sensitivity study writes besides its summary: every element's
tension per case (CSV), each case as a model file, and the Rerun recording
(one case per step of the ``case`` timeline)."""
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
                         row_shares=[1, 2, 2, 1]),
            column_shares=[3, 1]),
        rrb.TimePanel(timeline="case"),
        collapse_panels=True))
    return rec


def _log_cases(rec, start: int, cases, view, tension_max: float) -> None:
    import rerun as rr
    from ..recording import log_network

    names = view.model.element_names
    for b, c in enumerate(cases):
        k = start + b
        rec.set_time("case", sequence=k)
        log_network(rec, *view.result_at(b), tension_max=tension_max)
        ps = view.tension[b, names.index("proximal_slip")]
        ts = view.tension[b, names.index("terminal_slip")]
        rec.log("case", rr.TextDocument(
            f"**case {k}** ({c.get('variant', '')}): {c['topology'].replace('_', ' ')}, "
            f"{c['insertion']} insertion, {c['posture']}, {c['loading']} loading\n\n"
            f"proximal slip {ps:.1f} N, terminal slip {ts:.1f} N, residual "
            f"{view.residual[b]:.1e} N; colour scale 0–{tension_max:.0f} N",
            media_type=rr.MediaType.MARKDOWN))
        rec.log("slips/proximal", rr.Scalars(float(ps)))
        rec.log("slips/terminal", rr.Scalars(float(ts)))



def tension_rows(vname: str, cases, view) -> list:
    """CSV rows (variant, case factors, element, tension N, strain) of one
    variant's cases solved in ``view``."""
    names = view.model.element_names
    strings = [k for k, e in enumerate(view.model.elements) if e.kind == STRING]
    return [[vname, c["topology"], c["insertion"], c["posture"], c["loading"], names[k],
             f"{view.tension[b, k]:.6f}", f"{view.strain[b, k]:.6e}"]
            for b, c in enumerate(cases) for k in strings]


def write_tensions(path, rows) -> None:
    """tensions.csv, atomically."""
    write_csv(path, ["variant", "topology", "insertion", "posture", "loading", "element",
                     "tension", "strain"], rows)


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
    rec = _recording(path)
    k = 0
    for vname in variants:
        for cases_, view in views[vname]:
            _log_cases(rec, k, [dict(c, variant=vname) for c in cases_], view, tension_max)
            k += len(cases_)
    rec.flush()
    rec.disconnect()

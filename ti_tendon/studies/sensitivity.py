"""Sensitivity of the 3-D extensor mechanism to topology, a parameter and
posture (paper §II-C and §III, Figs. 6 and 7), in every variant of the
modelling choices (issue 11).

Methods.  Winslow's rhombus (`ti_tendon.finger`) is draped over a generic
index finger whose joint nodes are fixed in a posture — *extended* (10° at the
MCP, PIP and DIP) and *flexed* (45°, 45°, 10°), neutral ad-abduction.  Two
topologies (without and with the transverse bands of Garcia-Elias) × two
insertions of the cross strings (proximal, distal) × the postures × three
symmetric loadings (extensor: EE 100 N, DI 10 N, PI 10 N; interosseous: 10,
100, 100; full: 100 each) give 24 equilibria per *variant* (`finger.VARIANTS`:
where the transverse band runs, how rest lengths are set, where the nodes
sit).  Every string has E = 1 GPa and radius 0.5 mm.  All networks of one
structure (a topology and, with the band, the band's ends) — every variant,
insertion, posture and loading (and in the robustness study every sampled
finger: bone radii are a batched parameter) — are solved in one batch.

We report every element's tension, the proximal (central) and terminal slip
tensions and their ratio, and the paper's statistics: the mean ± SD, per
posture, of the change in each network element's tension (the three input
tendons excluded: their tension is the applied load) when the transverse band
is added (pairs matched on insertion and loading), and when the cross strings
insert distally instead of proximally (matched on topology and loading).
Absolute changes (N) are over all such elements; relative ones (%) by each of
`DEFINITIONS`: ``floor_1N`` |Δ|/T0 where the baseline T0 ≥ 1 N (the paper's
residual; the first version's only statistic, kept as ``changes``),
``max_pair`` |Δ|/max(T0, T1) where that is ≥ 1 N, ``floor_5N`` |Δ|/T0 where
T0 ≥ 5 N — over all three loadings and per loading.  SD is the sample SD;
medians are reported too.

Validity checks (not targets): the terminal : central slip tension ratio
beside Lee et al.'s cadaver value ≈ 1.7 : 1 (Lee, Chen, Towles & Kamper,
J. Biomech. Eng. 130:051014, 2008), and whether the lateral bands move
palmarly at the PIP in flexion (Harris & Rutledge, J. Bone Joint Surg. Am.
54:713–726, 1972): `finger.lateral_band_angle_at_pip` in the flexed against
the extended posture, matched on network and loading.

Run it with ``ti-tendon study sensitivity [--out DIR] [--postures ...]
[--no-rerun]`` or `run`.  This module builds, solves and summarises;
`sensitivity_statistics` computes the statistics, `sensitivity_figures` draws
and `sensitivity_output` writes the CSV, model files and Rerun recording.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .. import finger
from ..artifacts import write_json
from .units import SENSITIVITY as UNITS
from ..model import STRING
from .sensitivity_figures import fig6, fig7, fig_changes, fig_variant_ratios
from . import sensitivity_prestrain as prestrain
from .sensitivity_output import record, tension_rows, write_models, write_tensions
from .sensitivity_statistics import (DEFINITIONS, NETWORKS, PAPER, STAT_KEYS, changes,
                                     public_summary, statistics)

__all__ = ["DEFINITIONS", "NETWORKS", "PAPER", "STAT_KEYS", "build_cases",
           "case_name", "changes", "distinct_lists", "main", "merge_topologies", "report",
           "run", "solve_cases", "statistics", "structure_key", "variant_summary"]


def case_name(c: dict) -> str:
    return f"{c['topology']}-{c['insertion']}-{c['posture']}-{c['loading']}"


def _say(progress, msg: str) -> None:
    if progress:
        print(f"sensitivity: {msg}", file=sys.stderr, flush=True)


def structure_key(variant: str, topology: str) -> tuple:
    """Networks with equal keys share one structure (solved in one batch)."""
    v = finger.get_variant(variant)
    return (topology, v.band if topology == "with_transverse" else None)


def build_cases(variants, postures: dict, geometries=(None,)) -> dict:
    """Loaded models of every case: {(variant, topology): (cases, models)} with
    cases in geometry × insertion × posture × loading order.  ``geometries`` is
    a list used for every variant (None: the variant's own layout) or a mapping
    {layout name: list}.  Variants whose cases would be identical (e.g. the
    without-transverse networks of two variants that differ only in the band)
    share one list object, and a settling two variants share is solved once
    (`finger.networks`' ``memo``)."""
    out, made, memo = {}, {}, {}
    for vname in variants:
        v = finger.get_variant(vname)
        geoms = geometries[v.layout] if isinstance(geometries, dict) else geometries
        for topology in finger.TOPOLOGIES:
            same = (topology, v.rest, v.layout,
                    v.band if topology == "with_transverse" else None)
            if same in made:
                out[(vname, topology)] = made[same]
                continue
            unloaded = finger.networks(vname, topology, list(postures.items()),
                                       finger.INSERTIONS, geoms, memo=memo)
            cases, models = [], []
            for m in unloaded:
                c0 = m.extras["case"]
                for loading in finger.LOADINGS:
                    cases.append(dict(topology=topology, insertion=c0["insertion"],
                                      posture=c0["posture"], loading=loading))
                    models.append(finger.with_loading(m, loading))
            made[same] = out[(vname, topology)] = (cases, models)
    return out


def distinct_lists(built: dict) -> list:
    """The distinct case lists of `build_cases` (keys sharing one list object
    share one entry): [(cases, models), [keys]], in the order of ``built``."""
    out: list = []
    for key, cm in built.items():
        for entry in out:
            if entry[0] is cm:
                entry[1].append(key)
                break
        else:
            out.append((cm, [key]))
    return out


def solve_cases(built: dict, progress=None, max_iter: int = 200_000) -> dict:
    """Solve every distinct case list of `build_cases`, one `solve` call per
    structure (`finger.solve_networks`: every variant, insertion, posture,
    loading and finger of the structure in one batch, each network with its own
    bone radii): {key of ``built``: its `Result`} (keys sharing a list share
    one Result)."""
    groups: dict = {}
    for entry in distinct_lists(built):
        groups.setdefault(structure_key(*entry[1][0][:2]), []).append(entry)
    out = {}
    done = 0
    total = sum(len(cm[1]) for g in groups.values() for cm, _ in g)
    for key, g in groups.items():
        t0 = time.perf_counter()
        models = [m for cm, _ in g for m in cm[1]]
        result = finger.solve_networks(models, max_iter=max_iter)
        start = 0
        for cm, keys in g:
            part = result.take(slice(start, start + len(cm[1])))
            out.update({k: part for k in keys})
            start += len(cm[1])
        done += len(models)
        _say(progress, f"{done}/{total} networks solved ({key[0]}"
                       f"{', band ' + key[1] if key[1] else ''}: {len(models)} in "
                       f"{time.perf_counter() - t0:.1f} s, "
                       f"{int(np.sum(~result.converged))} not converged)")
    return out


def variant_summary(vname: str, cases, models, view, postures) -> dict:
    """Cases, table, statistics, slip ratios and validity checks of one variant."""
    names = view.model.element_names
    strings = [k for k, e in enumerate(view.model.elements) if e.kind == STRING]
    table, summary_cases, ratio, tc, angle = {}, [], {}, {}, {}
    for b, (c, m) in enumerate(zip(cases, models)):
        key = (c["topology"], c["insertion"], c["posture"], c["loading"])
        table[key] = {names[k]: float(view.tension[b, k]) for k in strings}
        ps, ts = table[key]["proximal_slip"], table[key]["terminal_slip"]
        ratio[key] = ps / ts if ts > 0 else None
        tc[key] = ts / ps if ps > 0 else None
        angle[key] = finger.lateral_band_angle_at_pip(m, view.positions[b])
        summary_cases.append(dict(c, variant=vname, converged=bool(view.converged[b]),
                                  residual=float(view.residual[b]),
                                  iterations=int(view.iterations[b]),
                                  proximal_slip=ps, terminal_slip=ts, ratio=ratio[key],
                                  lateral_band_angle_pip=angle[key]))
    return {"cases": summary_cases, "table": table, "ratio": ratio, "tc": tc, "angle": angle}


def merge_topologies(parts: list) -> dict:
    """One variant's `variant_summary` records of its two topologies as one."""
    return {k: {**parts[0][k], **parts[1][k]} if isinstance(parts[0][k], dict)
            else parts[0][k] + parts[1][k] for k in parts[0]}


def _summaries(variants, built, solved, postures, out: Path):
    """Per variant: its merged record, its (cases, view) per topology, and the
    CSV rows; writes each case's model file on the way."""
    rows, per_variant, views = [], {}, {}
    for vname in variants:
        parts, vparts = [], []
        for topology in finger.TOPOLOGIES:
            cm = built[(vname, topology)]
            view = solved[(vname, topology)]
            vparts.append((cm[0], view))
            parts.append(variant_summary(vname, cm[0], cm[1], view, postures))
            rows += tension_rows(vname, cm[0], view)
            folder = out / "models" if vname == finger.DEFAULT_VARIANT else \
                out / "models" / vname
            write_models(folder, vname, cm[0], cm[1], case_name)
        per_variant[vname] = merge_topologies(parts)
        views[vname] = vparts
    return per_variant, views, rows


def run(out="results/sensitivity", postures=("extended", "flexed"), rerun: bool = True,
        progress: bool = True, variants=None) -> dict:
    """Run the study and write its outputs into ``out`` (see the README).

    ``postures``: names from `finger.POSTURES`, or (name, (MCP, PIP, DIP))
    pairs, or a mapping; ``variants``: names from `finger.VARIANTS` (default
    all; the default variant is always included).  Returns the summary dict
    (also in summary.json); its top-level ``cases`` and ``changes`` and the
    figures fig6/fig7 are the default variant's."""
    out = Path(out)
    (out / "models").mkdir(parents=True, exist_ok=True)
    postures = dict(finger.named_postures(postures))
    variants = list(finger.VARIANTS) if variants is None else list(variants)
    for v in variants:
        finger.get_variant(v)
    if finger.DEFAULT_VARIANT not in variants:
        variants.insert(0, finger.DEFAULT_VARIANT)
    t0 = time.perf_counter()
    built = build_cases(variants, postures)
    build_s = time.perf_counter() - t0
    sweep = prestrain.add_cases(built, variants)
    _say(progress, f"{len(variants)} variants built in {build_s:.1f} s")
    t1 = time.perf_counter()
    solved = solve_cases(built, progress)
    solve_s = time.perf_counter() - t1
    per_variant, views, rows = _summaries(variants, built, solved, postures, out)
    write_tensions(out / "tensions.csv", rows)
    pv = {v: public_summary(per_variant[v], v, list(postures)) for v in variants}
    band_prestrain = prestrain.summarise(built, solved, sweep, per_variant, list(postures))
    d = pv[finger.DEFAULT_VARIANT]
    summary = {"default_variant": finger.DEFAULT_VARIANT,
               "cases": d["cases"], "changes": d["changes"],
               "variants": pv,
               "networks": [list(n) for n in NETWORKS],
               "definitions": DEFINITIONS,
               "paper": {f: {p: dict(zip(STAT_KEYS, v)) for p, v in dd.items()}
                         for f, dd in PAPER.items()},
               "band_prestrain": band_prestrain,
               "postures": {k: list(v) for k, v in postures.items()},
               "build_seconds": build_s, "solve_seconds": solve_s, "complete": True,
               "units": UNITS}
    write_json(out / "summary.json", summary)
    plist = list(postures)
    note = f" — variant {finger.DEFAULT_VARIANT}"
    fig6(per_variant[finger.DEFAULT_VARIANT]["table"], plist, out / "fig6_tensions.png", note)
    fig7(d["cases"], plist, out / "fig7_slip_ratio.png", note)
    fig_changes(pv, plist, out / "fig_changes.png")
    fig_variant_ratios(pv, plist, out / "fig_variant_ratios.png")
    if band_prestrain["variants"]:
        prestrain.figure(band_prestrain, plist, out / "fig_band_prestrain.png")
    if rerun:
        tmax = max(max(t.values()) for v in per_variant.values() for t in v["table"].values())
        record(out / "sensitivity.rrd", variants, views, tmax)
    return summary


def _fmt_stats(s: dict) -> str:
    return (f"{s['relative_mean']:5.1f} ± {s['relative_sd']:5.1f} % "
            f"({s['absolute_mean']:4.1f} ± {s['absolute_sd']:4.1f} N)")


def report(summary: dict) -> str:
    """The default variant's cases, and every variant's statistics beside the paper's."""
    lines = [f"variant {summary.get('default_variant', '')} (default):",
             f"{'topology':20s} {'insertion':9s} {'posture':9s} {'loading':12s} "
             f"{'proximal':>9s} {'terminal':>9s} {'ratio':>6s} {'sweeps':>7s} {'residual':>9s}"]
    for c in summary["cases"]:
        ratio = f"{c['ratio']:6.2f}" if c["ratio"] is not None else "   inf"
        lines.append(f"{c['topology']:20s} {c['insertion']:9s} {c['posture']:9s} "
                     f"{c['loading']:12s} {c['proximal_slip']:9.2f} {c['terminal_slip']:9.2f} "
                     f"{ratio} {c['iterations']:7d} {c['residual']:9.1e}"
                     + ("" if c["converged"] else "  NOT CONVERGED"))
    what = {"topology": "adding the transverse band", "insertion": "distal insertion"}
    for vname, v in summary.get("variants", {}).items():
        lines += ["", f"{vname}: change in element tension, mean ± SD (|Δ|/T0, T0 ≥ 1 N)"
                  f"{'' if v['all_converged'] else '  — NOT ALL CONVERGED'}  |  paper"]
        for f, by_posture in v["changes"].items():
            for p, s in by_posture.items():
                pp = PAPER.get(f, {}).get(p)
                paper = f"{pp[0]} ± {pp[1]} % ({pp[2]} ± {pp[3]} N)" if pp else "—"
                lines.append(f"  {what[f]:27s} {p:9s} {_fmt_stats(s)}  |  {paper}")
        for p, by in v["slip_ratio"].items():
            rs = [r for r in by["extensor"] if r]
            if rs:
                lines.append(f"  slip ratio, {p}, extensor loading: {min(rs):.2f} – {max(rs):.2f}")
    return "\n".join(lines)


def main(args) -> int:
    """``ti-tendon study sensitivity``: exit 0, or 3 if a case did not converge."""
    t0 = time.perf_counter()
    summary = run(args.out, postures=args.postures, rerun=not args.no_rerun, progress=True)
    print(report(summary))
    n_all = sum(len(v["cases"]) for v in summary["variants"].values())
    bad = {v: sum(not c["converged"] for c in s["cases"])
           for v, s in summary["variants"].items()}
    print(f"\n{n_all} cases ({len(summary['variants'])} variants) in "
          f"{time.perf_counter() - t0:.1f} s ({summary['solve_seconds']:.1f} s solving); "
          f"outputs in {args.out}", file=sys.stderr)
    if bad[summary["default_variant"]]:
        print(f"ti-tendon: {bad[summary['default_variant']]} case(s) of the default variant "
              "did not converge", file=sys.stderr)
        return 3
    for v, n in bad.items():
        if n:
            print(f"ti-tendon: note: variant {v}: {n} case(s) did not converge "
                  "(reported as all_converged: false)", file=sys.stderr)
    return 0

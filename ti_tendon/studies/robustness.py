"""Robustness of the paper's conclusions over plausible fingers (issue 11;
beyond the paper, whose conclusions rest on one hand-drawn geometry).

``ti-tendon study robustness --samples N --seed S --out DIR`` samples N fingers
(`RANGES`: segment lengths, bone radii, junction and insertion positions, the
interossei's line of action — each uniform within a stated range, with its
source or reason), builds every variant of the sensitivity study
(`finger.VARIANTS`) on each, and solves each variant's 24 cases.  Samples are
processed in chunks (``--chunk``, default `CHUNK`), and bone radii are a batched
parameter of the solver: per chunk, every structure (a topology, and with the
transverse band the band's ends) is one `ti_tendon.solve` call whose batch holds
every sampled finger, variant, insertion, posture and loading of that structure
(`finger.solve_networks`; the form-found variants' settling likewise, one call
per variant and topology).  Each network keeps its own finger's bone radii and
step caps, so every answer is bit for bit the one its finger gives solved alone
(tests/test_robustness.py).  Chunks run side by side in worker processes
(``--workers``, `ti_tendon.pool`; Taichi holds the GIL while a kernel runs, so
one process could not overlap its one-core Python with the solve) and are
written in sample order.

Sample ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone, so
any sample can be rebuilt from (seed, i) (`sample_geometry`) whatever N is.

Outputs in DIR, written atomically, so an interruption (Ctrl-C) loses at most
the chunks being solved: ``summary.json`` (after a chunk at most every
`SUMMARY_EVERY_S`, after the last one and when interrupted) —
``complete`` (false until the last sample is done), ``n_done``, ``samples``
(each sample's parameters and, per variant, its statistics: the sensitivity
study's ``changes``, slip ratios and validity checks, and whether all 24 cases
converged), ``ranges``, ``converged_fraction`` (per variant), ``conclusions``
(the default variant's; ``conclusions_by_variant`` for all), each
``{"fraction", "definition", "n"}`` over the samples whose variant converged;
``checkpoint.npz`` (after every chunk; `ti_tendon.checkpoint`: the finished
samples and the run's identity — seed, variants, postures, sweeps, ranges),
from which ``--resume``
continues (with another ``--samples`` too: sample i depends on (seed, i) only);
``fig_robustness.png`` (at the end); and ``robustness.rrd`` (one sample per
step of the ``sample`` timeline: the default variant's flexed, extensor-loaded
networks, via `ti_tendon.recording.log_network`; a resumed run's recording
starts at its first new sample).  Progress: one line per finished chunk on
stderr when it is not a terminal, a bar when it is.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import finger
from ..artifacts import write_json
from ..checkpoint import load_study_checkpoint, save_study_checkpoint
from ..progress import progress as progress_bar
from .units import ROBUSTNESS as UNITS
from ..errors import UsageError
from ..pool import drive, open_pool, sigterm_as_interrupt
from .robustness_figures import fig_robustness, log_samples, new_recording
from .sensitivity import build_cases, merge_topologies, solve_cases, variant_summary
from .sensitivity_statistics import PAPER, STAT_KEYS, public_summary, ratio_extremes

# name: (low, high, what it scales, source or reason).  Uniform draws.
RANGES = {
    "length_scale": (0.88, 1.12, "all four segment lengths × this (finger size)",
                     "adult index-finger length varies with a coefficient of variation of "
                     "about 5–6 % (anthropometric surveys); ±12 % ≈ ±2 SD"),
    "length_metacarpal": (0.95, 1.05, "metacarpal length × this (proportions)",
                          "segment proportions vary less than size; ±5 % ≈ ±1.5 SD of "
                          "phalangeal proportions (our reading of hand anthropometry)"),
    "length_proximal": (0.95, 1.05, "proximal phalanx length × this", "as length_metacarpal"),
    "length_middle": (0.95, 1.05, "middle phalanx length × this", "as length_metacarpal"),
    "length_distal": (0.95, 1.05, "distal phalanx length × this", "as length_metacarpal"),
    "radius_scale": (0.85, 1.15, "all four bone radii × this",
                     "the paper's radii (10, 8, 6, 4 mm) are round schematic numbers; "
                     "±15 % brackets them"),
    "junction_shift": (-0.07, 0.08, "added to the C1 and I_s level (fraction of the "
                                        "proximal phalanx)",
                       "schematic 0.37 → 0.30–0.45 (below 0.30 strings reach the MCP crease, "
                       "which the solver cannot hold yet); anatomical 0.15/0.25 shifted alike"),
    "junction_angle": (-10.0, 10.0, "added to the I_s angle from dorsal, degrees",
                       "dorsolateral, the layouts' 75° ± 10°"),
    "lateral_angle": (-10.0, 10.0, "added to the L_s angle from dorsal, degrees",
                      "lateral bands dorsal of the PIP axis in extension (Harris & "
                      "Rutledge 1972); 75° ± 10°"),
    "insertion_shift": (-0.05, 0.05, "added to both insertion levels of C2 and L_s",
                        "schematic 0.55/0.80, anatomical 0.75/0.88 (the paper gives none; "
                        "Zancolli: near the PIP); kept below 0.93 of the phalanx"),
    "convergence_shift": (-0.10, 0.10, "added to the T level on the middle phalanx",
                          "lateral bands converge over the distal half of the middle "
                          "phalanx (triangular ligament); 0.60 ± 0.10"),
    "ps_margin": (0.5, 1.5, "PS this many mm beyond the proximal phalanx's end sphere",
                  "the central slip inserts on the dorsal base of the middle phalanx; "
                  "the schematic 6 mm is 0.7 mm beyond the sphere"),
    "ts_margin": (0.3, 1.0, "TS this many mm beyond the middle phalanx's end sphere",
                  "terminal slip on the dorsal base of the distal phalanx; schematic "
                  "0.5 mm beyond"),
    "interosseous_palmar": (0.15, 0.35, "palmar component of the DI/PI line (per unit "
                                        "proximal)",
                            "the interossei pass palmar of the MCP axis; schematic 0.25"),
    "interosseous_outward": (0.05, 0.25, "outward component of the DI/PI line",
                             "the interossei lie beside the metacarpal; schematic 0.15"),
    "interosseous_input": (0.80, 0.90, "DI_in level on the metacarpal (draped variant)",
                           "beside the metacarpal head; schematic 0.85"),
}
# Sweeps per network: every converging case needs < 5,000 (the anatomical
# flexed ones the most); a network stuck at a crease would otherwise hold its
# batch for 200,000.
MAX_ITER = 10_000
CHUNK = 25           # samples per chunk: 25 × 60 networks in the largest solve call
CHECKPOINT = "checkpoint.npz"
# summary.json is rewritten after a chunk at most this often (and after the last
# chunk, and when interrupted); checkpoint.npz after every chunk.  Rounding and
# writing the whole summary cost the driver 0.6 s of CPU at 250 samples, growing
# with the run: after each of the 40 chunks of a 1,000-sample run (one every
# ~40 s with two workers) ~50 s in all, taken from the workers' cores.
SUMMARY_EVERY_S = 120.0
BAND = ("transverse_r", "transverse_u")
BAND_TAUT = 0.01   # N: above this the transverse band carries tension
BAND_DEFINITION = ("the transverse band (either side) carries more than 0.01 N in at least one "
                   "with-transverse case (any loading, posture or insertion) of the sample")
PAPER_RATIO_CLAIM = "flexed, extensor loading: ratios both below and above 1"


def sample_parameters(seed: int, i: int) -> dict:
    """The parameters of sample ``i`` (drawn from default_rng([seed, i]) only)."""
    rng = np.random.default_rng([int(seed), int(i)])
    return {k: float(rng.uniform(lo, hi)) for k, (lo, hi, _, _) in RANGES.items()}


def geometry_from(p: dict, base: finger.Geometry = finger.SCHEMATIC) -> finger.Geometry:
    """The `finger.Geometry` of one parameter set (see `RANGES`) on a ``base``
    layout (`finger.SCHEMATIC` or `finger.ANATOMICAL`)."""
    seg = {b: base.segment_length[b] * p["length_scale"] * p[f"length_{b}"]
           for b in finger.BONES}
    rad = {b: base.bone_radius[b] * p["radius_scale"] for b in finger.BONES}
    lay = base.layout
    layout = dict(lay)
    layout["C1"] = ("proximal", lay["C1"][1] + p["junction_shift"], 0.0)
    layout["I"] = ("proximal", lay["I"][1] + p["junction_shift"],
                   lay["I"][2] + p["junction_angle"])
    layout["L"] = ("proximal", None, lay["L"][2] + p["lateral_angle"])
    layout["T"] = ("middle", lay["T"][1] + p["convergence_shift"], 0.0)
    layout["DI_in"] = ("metacarpal", p["interosseous_input"], lay["DI_in"][2])
    ps = math.sqrt(rad["proximal"] ** 2 - rad["middle"] ** 2) + p["ps_margin"]
    ts = math.sqrt(rad["middle"] ** 2 - rad["distal"] ** 2) + p["ts_margin"]
    ins = {k: min(0.93, f + p["insertion_shift"]) for k, f in base.insertion_fraction.items()}
    return finger.Geometry(segment_length=seg, bone_radius=rad, layout=layout,
                           insertion_fraction=ins, ps_offset=ps, ts_offset=ts,
                           interosseous_line=(-1.0, p["interosseous_outward"],
                                              -p["interosseous_palmar"]),
                           input_tendon_length=base.input_tendon_length)


def sample_geometries(seed: int, i: int) -> dict:
    """Sample ``i`` of ``seed`` on every layout: {layout name: Geometry}."""
    p = sample_parameters(seed, i)
    return {name: geometry_from(p, base) for name, base in finger.LAYOUTS.items()}


def sample_geometry(seed: int, i: int, layout: str = "schematic") -> finger.Geometry:
    """Sample ``i`` of ``seed`` as a geometry on ``layout`` (what the study solved)."""
    return sample_geometries(seed, i)[layout]


# --- the claims ------------------------------------------------------------------
CLAIMS = {
    "topology_changes_tensions": (
        "adding the transverse band changes element tensions by more than the paper's "
        "1 N residual on average (absolute mean of |Δ|) in both postures",
        lambda s: all(s["changes"]["topology"][p]["absolute_mean"] > 1.0
                      for p in ("extended", "flexed"))),
    "changes_larger_in_flexion": (
        "the relative mean change (|Δ|/T0, T0 ≥ 1 N) is larger in flexion than in "
        "extension, for the topology and for the insertion",
        lambda s: all(s["changes"][f]["flexed"]["relative_mean"]
                      > s["changes"][f]["extended"]["relative_mean"]
                      for f in ("topology", "insertion"))),
    "insertion_matters_as_much_as_topology": (
        "the relative mean change from the distal insertion is at least that from adding "
        "the band, in both postures",
        lambda s: all(s["changes"]["insertion"][p]["relative_mean"]
                      >= s["changes"]["topology"][p]["relative_mean"]
                      or math.isnan(s["changes"]["topology"][p]["relative_mean"])
                      for p in ("extended", "flexed"))),
    "flexed_extensor_ratios_both_sides_of_1": (
        "in flexion under extensor loading the proximal/terminal slip ratios of the four "
        "networks fall on both sides of 1 (a slack terminal slip counts as > 1)",
        lambda s: ratio_extremes(s["slip_ratio"]["flexed"]["extensor"])[0] < 1.0
        < ratio_extremes(s["slip_ratio"]["flexed"]["extensor"])[1]),
}
CHECKS = {
    "lateral_bands_move_palmarly": (
        "the lateral band crosses the PIP further palmar in flexion than in extension in "
        "every matched network and loading (Harris & Rutledge 1972)",
        lambda s: bool(s["checks"]["lateral_bands_move_palmarly"])),
    "terminal_to_central_near_lee": (
        "the mean terminal : central slip ratio over the 24 cases lies within a factor "
        "1.5 of Lee et al.'s 1.7 (1.13–2.55)",
        lambda s: s["checks"]["terminal_to_central_mean"] is not None
        and 1.7 / 1.5 <= s["checks"]["terminal_to_central_mean"] <= 1.7 * 1.5),
}


def fractions(samples: list, variant: str, table: dict = CLAIMS) -> dict:
    """{claim: {"fraction", "definition", "n"}} over the samples whose ``variant``
    converged in all 24 cases (fraction None when there are none)."""
    stats = [s["variants"][variant] for s in samples
             if s["variants"].get(variant, {}).get("all_converged")]
    out = {}
    for name, (definition, holds) in table.items():
        n_true = sum(bool(holds(s)) for s in stats)
        out[name] = {"fraction": n_true / len(stats) if stats else None,
                     "definition": definition, "n": len(stats)}
    return out


# --- one chunk of samples -----------------------------------------------------------
def _sample_stats(public: dict) -> dict:
    keep = {k: public[k] for k in ("all_converged", "changes", "slip_ratio")}
    st = public["statistics"]
    keep["relative_means"] = {d: {f: {p: st[d]["all"][f][p]["relative_mean"]
                                      for p in st[d]["all"][f]} for f in st[d]["all"]}
                              for d in st}
    c = public["checks"]
    keep["checks"] = {k: c.get(k) for k in ("terminal_to_central_mean",
                                             "terminal_to_central_range",
                                             "palmar_shift_deg",
                                             "lateral_bands_move_palmarly")}
    return keep


def solve_chunk(indices, seed: int, variants, postures: dict, max_iter: int, progress):
    """Build and solve every variant for the samples ``indices``, all in the same
    batched calls: (list of per-sample dicts, {(variant, k): [(cases, models,
    Result) per topology]} for recording, k the sample's place in ``indices``,
    each Result holding that sample's networks with the sample's own model)."""
    params = [sample_parameters(seed, i) for i in indices]
    geoms = {name: [geometry_from(p, base) for p in params]
             for name, base in finger.LAYOUTS.items()}
    built = build_cases(variants, postures, geoms)
    solved = solve_cases(built, progress, max_iter=max_iter)
    per = len(finger.INSERTIONS) * len(postures) * len(finger.LOADINGS)
    out = [{"index": int(i), "parameters": p, "variants": {}} for i, p in zip(indices, params)]
    views = {}
    for vname in variants:
        v = finger.get_variant(vname)
        for k in range(len(indices)):
            parts = []
            sl = slice(k * per, (k + 1) * per)
            for topology in finger.TOPOLOGIES:
                cases, models = built[(vname, topology)]
                view = dataclasses.replace(solved[(vname, topology)].take(sl),
                                           model=models[k * per])
                parts.append(variant_summary(vname, cases[sl], models[sl], view, postures))
                views.setdefault((vname, k), []).append((cases[sl], models[sl], view))
            public = public_summary(merge_topologies(parts), vname, list(postures))
            stats = _sample_stats(public)
            band = [max(t[n] for n in BAND) for key, t in parts[1]["table"].items()]
            stats["band_tension_max"] = float(max(band))
            stats["band_carries_tension"] = bool(max(band) > BAND_TAUT)
            if v.rest != "draped":
                forms = [m.extras.get("_form", {}) for t in finger.TOPOLOGIES
                         for m in built[(vname, t)][1][sl]]
                stats["form_residual_max"] = float(max(f.get("residual", 0.0) for f in forms))
                stats["settle_move_max"] = float(max(f.get("settle_move", 0.0) for f in forms))
                stats["settled"] = bool(all(f.get("settled", True) for f in forms))
            out[k]["variants"][vname] = stats
    return out, views


def chunk_task(indices, seed: int, variants, postures: dict, max_iter: int,
               record_variant: str | None):
    """`solve_chunk` as a pool task (this process or a worker): the chunk's
    per-sample dicts and, for ``record_variant`` (None: no recording), only the
    networks `log_samples` draws (flexed, extensor loading), so a worker sends
    back little."""
    import os
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    chunk_samples, views = solve_chunk(indices, seed, variants, postures, max_iter,
                                       progress=False)
    drawn = {}
    for k in range(len(indices)) if record_variant else ():
        drawn[(record_variant, k)] = []
        for cases, models, view in views[(record_variant, k)]:
            sel = [b for b, c in enumerate(cases)
                   if c["posture"] == "flexed" and c["loading"] == "extensor"]
            drawn[(record_variant, k)].append(([cases[b] for b in sel],
                                               [models[b] for b in sel], view.take(sel)))
    return chunk_samples, drawn


def identity(seed: int, variants, postures: dict, max_iter: int) -> dict:
    """What a run is (a checkpoint of another identity is refused on resume):
    seed, variants, postures (degrees), sweeps per network and the ranges."""
    return {"study": "robustness", "seed": int(seed), "variants": list(variants),
            "postures": {k: list(v) for k, v in postures.items()}, "max_iter": int(max_iter),
            "ranges": {k: [lo, hi] for k, (lo, hi, _, _) in RANGES.items()}}


# --- the study -----------------------------------------------------------------------
def run(out="results/robustness", samples: int = 10, seed: int = 0, variants=None,
        chunk: int = CHUNK, max_iter: int = MAX_ITER, rerun: bool = True,
        progress: bool = True, resume: bool = False, workers: int | None = None) -> dict:
    """Sample ``samples`` fingers from ``seed`` and solve every variant's 24 cases on
    each (``chunk`` samples per batch); write DIR/checkpoint.npz after every
    chunk, summary.json (see the module docstring), fig_robustness.png at the
    end, and robustness.rrd.
    ``resume``: continue from DIR/checkpoint.npz (same seed, variants, postures,
    sweeps and ranges; any ``samples``).  ``workers``: chunks solved side by side
    in worker processes (`ti_tendon.pool`; default one per CPU, at most one per
    chunk; 1: in this process) — the answers do not depend on it.  Returns the
    summary dict."""
    out = _checked_options(samples, chunk, workers, out)
    variants = list(finger.VARIANTS) if variants is None else list(variants)
    for v in variants:
        finger.get_variant(v)
    if finger.DEFAULT_VARIANT not in variants:
        variants.insert(0, finger.DEFAULT_VARIANT)
    postures = dict(finger.named_postures(("extended", "flexed")))
    ident = identity(seed, variants, postures, max_iter)
    ckpt = out / CHECKPOINT
    kept, before = _resumed(ckpt, ident, resume, progress)
    done = kept[:samples]              # (a smaller --samples: the checkpoint keeps the rest)
    out.mkdir(parents=True, exist_ok=True)
    ranges = {k: {"low": lo, "high": hi, "what": w, "source": src}
              for k, (lo, hi, w, src) in RANGES.items()}
    rec = new_recording(out / "robustness.rrd") if rerun and len(done) < samples else None
    t0 = time.perf_counter()
    bar = progress_bar(total=samples, desc="robustness", unit="sample", initial=len(done),
                       enabled=progress)

    last_summary = [-math.inf, 0]   # when summary.json was last written, with how many samples

    def write(complete: bool, force: bool = False) -> dict:
        elapsed = before + time.perf_counter() - t0
        summary = _summary(done, samples, seed, variants, ranges, elapsed, complete)
        save_study_checkpoint(ckpt, ident, {"samples": done if len(done) >= len(kept) else kept,
                                            "seconds": elapsed}, {})
        now = time.perf_counter()
        if complete or force or now - last_summary[0] >= SUMMARY_EVERY_S:
            write_json(out / "summary.json", summary)
            last_summary[:] = [now, len(done)]
        return summary

    n0 = len(done)
    chunks = [list(range(a, min(samples, a + chunk))) for a in range(len(done), samples, chunk)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(chunks)))
    record = finger.DEFAULT_VARIANT if rec is not None else None
    finished = {}                      # chunk → its result, until the chunks before it are in
    queue = iter(range(len(chunks)))

    def task(j):
        return [(j, chunk_task, (chunks[j], seed, variants, postures, max_iter, record))]

    def on_result(j, result):
        nonlocal summary
        finished[j] = result
        for jj in sorted(finished):    # written in sample order: the checkpoint is a prefix
            if chunks[jj][0] != len(done):
                break
            chunk_samples, views = finished.pop(jj)
            done.extend(chunk_samples)
            if rec is not None:
                log_samples(rec, chunk_samples, views, finger.DEFAULT_VARIANT, 200.0)
            summary = write(len(done) == samples)
            left = (time.perf_counter() - t0) / (len(done) - n0) * (samples - len(done))
            conv = ", ".join(f"{v} {summary['converged_fraction'][v]:.0%}" for v in variants)
            bar.set_postfix_str(f"~{left:.0f} s left; converged: {conv}")
            bar.update(len(chunk_samples))
        return next((task(k) for k in queue), [])

    try:
        summary = write(len(done) == samples) if done else {}
        first = [t for _ in range(workers) for t in next((task(k) for k in queue), [])]
        with sigterm_as_interrupt():
            drive(open_pool(workers), first, on_result)
    finally:
        bar.close()
        if done and last_summary[1] != len(done):   # (interrupted): the samples finished
            write(False, force=True)
        if rec is not None:
            rec.flush()
            rec.disconnect()
    fig_robustness(done, variants, out / "fig_robustness.png")
    return summary


def _checked_options(samples, chunk, workers, out) -> Path:
    """The run's options checked before any work (`UsageError`, one line); the
    output folder as a Path."""
    if not isinstance(samples, (int, np.integer)) or samples < 1:
        raise UsageError(f"--samples must be a whole number ≥ 1, got {samples!r}")
    if not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise UsageError(f"--chunk must be a whole number ≥ 1, got {chunk!r}")
    if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
        raise UsageError(f"--workers must be a whole number ≥ 1, got {workers!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    return out


def _resumed(ckpt: Path, ident: dict, resume: bool, progress: bool) -> tuple[list, float]:
    """(the samples a checkpoint holds, its seconds) when resuming from one,
    else ([], 0); a checkpoint of another run is refused (`StudyError`)."""
    if resume and ckpt.exists():
        meta, _ = load_study_checkpoint(ckpt, ident, what="robustness run")
        return list(meta["samples"]), float(meta["seconds"])
    if resume and progress:
        print(f"ti-tendon study robustness: no checkpoint in {ckpt.parent}, starting afresh",
              file=sys.stderr)
    return [], 0.0


def _summary(done, samples, seed, variants, ranges, elapsed, complete) -> dict:
    conv = {v: float(np.mean([s["variants"][v]["all_converged"] for s in done]))
            for v in variants}
    by_variant = {v: fractions(done, v) for v in variants}
    checks = {v: fractions(done, v, CHECKS) for v in variants}
    band = {}
    for v in variants:
        got = [s["variants"][v]["band_carries_tension"] for s in done
               if s["variants"][v].get("all_converged")]
        band[v] = {"fraction": float(np.mean(got)) if got else None,
                   "definition": BAND_DEFINITION, "n": len(got)}
    return {"seed": int(seed), "n_samples": int(samples), "n_done": len(done),
            "default_variant": finger.DEFAULT_VARIANT, "variants": list(variants),
            "ranges": ranges, "converged_fraction": conv,
            "conclusions": by_variant[finger.DEFAULT_VARIANT],
            "conclusions_by_variant": by_variant, "checks_by_variant": checks,
            "band_tension_fraction": band,
            "paper": {f: {p: dict(zip(STAT_KEYS, v)) for p, v in d.items()}
                      for f, d in PAPER.items()},
            "samples": done, "seconds": elapsed, "complete": bool(complete),
            "units": UNITS}


def report(summary: dict) -> str:
    lines = [f"{summary['n_done']} sampled fingers (seed {summary['seed']}); "
             "fraction of converged samples where each claim holds:"]
    names = list(CLAIMS) + list(CHECKS)
    # the claims numbered, their full names below (cut to fit, they read alike)
    lines.append(f"{'variant':24s} {'conv':>5s} "
                 + " ".join(f"{'[' + str(i + 1) + ']':>5s}" for i in range(len(names))))
    for v in summary["variants"]:
        c = {**summary["conclusions_by_variant"][v], **summary["checks_by_variant"][v]}
        cells = [f"{'—':>5s}" if c[n]["fraction"] is None else f"{c[n]['fraction']:5.0%}"
                 for n in names]
        lines.append(f"{v:24s} {summary['converged_fraction'][v]:5.0%} " + " ".join(cells))
    lines += [f"  [{i + 1}] {n}" for i, n in enumerate(names)]
    band = summary.get("band_tension_fraction", {})
    if band:
        cell = lambda f: "—" if f is None else f"{f:.0%}"
        lines.append("band carries tension (> 0.01 N) in at least one loading: "
                     + ", ".join(f"{v} {cell(b['fraction'])}" for v, b in band.items()))
    return "\n".join(lines)


def main(args) -> int:
    """``ti-tendon study robustness``: exit 0, or 3 if a sample of the default
    variant did not converge."""
    summary = run(args.out, samples=args.samples, seed=args.seed,
                  chunk=getattr(args, "chunk", None) or CHUNK,
                  rerun=not getattr(args, "no_rerun", False), progress=True,
                  resume=getattr(args, "resume", False), workers=getattr(args, "workers", None))
    print(report(summary))
    print(f"\n{summary['n_done']} samples in {summary['seconds']:.1f} s; outputs in {args.out}",
          file=sys.stderr)
    return 0 if summary["converged_fraction"][finger.DEFAULT_VARIANT] == 1.0 else 3

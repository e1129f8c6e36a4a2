"""Study: estimation–exploration versus random testing (paper §II-E, Fig. 11) —
the thin runner behind ``ti-tendon explore``.

    ti-tendon explore TARGET [--runs 10] [--tests 20] [--seed S] [--workers N]
                     [--preset ours|paper] [--chooser NAME ...]
                     [--population P] [--stagnation G]
                     [--scheduler HOST:PORT] [--test-space declared|vertical]
                     [--disagreement scaled|relative] [--refine K] [--force]
                     [--out DIR] [--resume]
    ti-tendon explore --targets N [--seed S] ...      # N generated planar targets

For each of ``runs`` runs and each arm — a test chooser by registry name
(`ti_tendon.inference.choosers`: ``--chooser`` names them, default
``disagreement``, the paper's rule; ``random`` is always there) — an
`ti_tendon.inference.eea.EEARun` performs ``tests`` cycles (test → restart →
evolve to stagnation → objective error).  Run k of every arm shares its random
streams (starting populations, first test), so the arms are paired and their
first cycle is identical: it is computed once and given to every arm.
``--preset`` picks the settings (`PRESETS`: ``ours``, the default, or
``paper``, §II-E as written; docs/eea.md).  ``--targets N`` runs the study on
N generated targets (`run_generated`, `ti_tendon.inference.generate`).

The unit of work is *one cycle of one run* (`cycle_task`): it receives the
run's state and returns the new state and the cycle's record.  The driver
(this process) hands cycles to a pool (`ti_tendon.pool`: this process,
``workers`` spawned processes, or a Dask cluster with ``scheduler``) and
writes every checkpoint and result itself, so ``--resume`` works the same
wherever the cycles ran, and results do not depend on where they ran.  Before
any work the target's data are checked for identifiability
(`ti_tendon.inference.identify`; ``force=True`` skips it).

Output folder (default ``results/explore-TARGET``), every file written
atomically:

* ``runs/<arm>_<kk>.npz`` — the run's checkpoint after every cycle (RNG
  states, populations with their warm-start states, tests, observations,
  records; `ti_tendon.checkpoint`); ``--resume`` continues every run from its
  checkpoint and ends exactly where the uninterrupted study ends;
* ``runs/<arm>_<kk>.json`` — the run's records so far (human-readable);
* ``summary.json`` — ``{"target", "runs", "arms": {"intelligent": {"error":
  [[per run, after each test]], "similarity": [[the best model's topological
  similarity to the target on the held-out tests, docs/canonical.md]], ...,
  "test_spread": [per run]}, "random":
  {...}}, "p_values": [per test count]}`` plus means, standard errors, timings
  and the configuration; ``p_values[k]`` is Welch's t-test (one-sided:
  intelligent < random) on the errors after k + 1 tests (null where undefined);
* ``fig11_error.png`` — `ti_tendon.inference.figures.fig11`.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..artifacts import write_json
from ..errors import StudyError
from ..inference.eea import ARMS, EEAConfig, spread_of_tests
from ..inference.targets import Target, load_target, target_payload
from ..pool import drive, open_pool, sigterm_as_interrupt
from .eea_cycle import _Chain, cycle_task, run_one  # noqa: F401  (run_one: the study API)
from .eea_statistics import (_mean_of, comparison_table, diagnosis_of,  # noqa: F401
                             pooled_table, stall_fraction, summarize, welch_less)
from .units import explore_units

DEFAULT_RUNS = 10
DEFAULT_TESTS = 20

__all__ = ["DEFAULT_RUNS", "DEFAULT_TESTS", "StudyError", "cycle_task", "default_config",
           "main", "run", "run_one", "summarize", "welch_less"]


# Presets (``explore --preset NAME``): overrides of `EEAConfig`'s defaults.
# "ours" is today's default; "paper" follows §II-E word for word where the paper
# speaks (docs/eea.md lists every choice it makes where the paper is silent).
PRESETS = {
    "ours": {},
    "paper": {
        "test_space": "vertical",      # "vertical tension at the input nodes"
        "population": 60,              # "two populations of models has 60 candidate models"
        "n_populations": 2,
        "restart": "shared",           # "the best model from the previous iteration with 59
                                       # new random models"
        "candidates": 2000,            # "delivering 2000 random tests to the fittest models"
        "stagnation": 150,             # "does not change in 150 generations"
        "crossover": "gaussian", "crossover_rate": 0.95, "mutation_rate": 0.05,
        "heldout": 100,                # "over 100 random tests"
        "objective": "paper",          # "maximal Euclidean norm of the differences in
                                       # measured reaction forces plus differences in
                                       # location of input nodes"
    },
}
DEFAULT_PRESET = "ours"


def default_config(preset: str = DEFAULT_PRESET) -> EEAConfig:
    """The settings of ``ti-tendon explore --preset PRESET`` (`PRESETS`)."""
    if preset not in PRESETS:
        raise StudyError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    return EEAConfig(**PRESETS[preset])


def run(target, *, runs: int = DEFAULT_RUNS, n_tests: int = DEFAULT_TESTS, seed: int = 0,
        workers: int | None = None, out=None, resume: bool = False,
        config: EEAConfig | None = None, progress: bool = True, figures: bool = True,
        arms=ARMS, scheduler: str | None = None, force: bool = False,
        preset: str | None = None) -> dict:
    """Run (or resume) the study; returns the summary (also in summary.json).

    ``target``: a `Target`, a bundled name or a target file.  ``workers``: the
    number of local processes (default: as many as CPUs, at most one per run;
    1 runs in this process); ``scheduler``: a Dask scheduler address instead.
    ``force``: skip the identifiability check.  ``arms``: test choosers by
    registry name (`ti_tendon.inference.choosers`), one arm each; ``preset``:
    the preset's name, recorded in the summary."""
    from ..inference.choosers import canonical_name

    arms = tuple(dict.fromkeys(arms))
    for arm in arms:
        canonical_name(arm)                        # ValueError for an unknown chooser
    config = config or default_config()
    target = _checked_target(target, config, force)
    out = Path(out) if out is not None else Path("results") / f"explore-{target.name}"
    ncpu = os.cpu_count() or 1
    n_chains = runs * len(arms)
    workers = max(1, min(workers or ncpu, n_chains))
    if (workers > 1 or scheduler) and not target.source:
        raise StudyError("a target built in memory cannot be sent to worker processes: "
                         "use workers=1 or a target file")
    remote = open_pool(scheduler=scheduler) if scheduler else None   # connect before any work
    chains = _chains(target, config, arms, runs, n_tests, seed, out, resume)
    where = f"scheduler {scheduler}" if scheduler else f"{workers} worker(s)"

    wall_before, where_before = _legs_before(out) if resume else (0.0, None)
    if where_before and where_before != where:
        where = f"{where_before}, then {where}"
    t0 = time.perf_counter() - wall_before
    done0 = sum(min(c.done, n_tests) for c in chains.values())
    from ..progress import progress as progress_bar   # a bar on a terminal, else a line per test

    bar = progress_bar(total=n_chains * n_tests, initial=done0, desc=f"explore {target.name}",
                       unit="test", enabled=progress)
    status = {}

    def summary_now(finished=False):
        return _write_summary(out, target, chains, runs, n_tests, seed, config, arms,
                              time.perf_counter() - t0, where, finished=finished,
                              preset=preset)

    def on_msg(msg):
        kind, arm, k = msg[:3]
        status[(arm, k)] = f"{arm[0]}{k}: test {msg[3]} gen {msg[4]}"
        bar.set_postfix_str(" | ".join(status[key] for key in sorted(status)[-4:]), refresh=True)

    def next_of(key):
        c = chains[key]
        return [] if c.done >= n_tests else [(key, cycle_task, (c.spec, c.state))]

    def on_result(key, result):
        meta, arrays, rec = result
        keys = [key]
        if key[0] == "shared":                      # the first cycle, for both arms
            keys = [(arm, key[1]) for arm in arms]
        for kk in keys:
            m = {**meta, "arm": kk[0]}
            chains[kk].save(m, arrays)
            status[kk] = f"{kk[0][0]}{kk[1]}: {chains[kk].done} tests err {rec['error']:.3f}"
            bar.set_postfix_str(" | ".join(status[x] for x in sorted(status)[-4:]),
                                refresh=True)
            bar.update(1)
        summary_now()
        return [t for kk in keys for t in next_of(kk)]

    try:
        with sigterm_as_interrupt():
            drive(remote or open_pool(workers, on_message=on_msg),
                  _first_tasks(chains, arms, runs, n_tests, next_of), on_result, on_msg)
    finally:
        bar.close()
    summary = summary_now(finished=True)
    _write_figures_and_table(out, summary, target, chains, arms, runs, n_tests, figures)
    return summary


def _first_tasks(chains: dict, arms, runs: int, n_tests: int, next_of) -> list:
    """The tasks a study starts with: each run's next cycle — for a fresh run with
    several arms, its first cycle once, shared by the arms (paired runs)."""
    tasks = []
    for k in range(runs):
        fresh = [arm for arm in arms if chains[(arm, k)].done == 0]
        if len(arms) > 1 and len(fresh) == len(arms) and n_tests > 0:
            tasks.append((("shared", k), cycle_task, (chains[(arms[0], k)].spec, None)))
        else:
            tasks += [t for arm in arms for t in next_of((arm, k))]
    return tasks


def _chains(target: Target, config: EEAConfig, arms, runs: int, n_tests: int, seed: int,
            out: Path, resume: bool) -> dict:
    """Every run of every arm, {(arm, run): `_Chain`}, with its checkpoint when
    resuming (a fresh study first removes the runs' old files)."""
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        for pattern in ("*.npz", "*.json"):
            for old in (out / "runs").glob(pattern) if (out / "runs").exists() else ():
                old.unlink()
    payload = target_payload(target)
    specs = [{"target": payload, "arm": arm, "run": k, "seed": int(seed), "tests": int(n_tests),
              "config": config.to_dict(), "out": str(out), "resume": bool(resume)}
             for k in range(runs) for arm in arms]
    return {(s["arm"], s["run"]): _Chain(target, s) for s in specs}


def _checked_target(target, config: EEAConfig, force: bool) -> Target:
    """The study's `Target` (from a name or file): one that declares random tests
    and, unless ``force``, passes the identifiability check."""
    if not isinstance(target, Target):
        target = load_target(target)
    if target.random is None:
        raise StudyError(f"{target.source}: estimation–exploration draws random tests, but "
                         "[inference] declares no 'random' tests")
    if not force:
        from ..inference.identify import check_identifiable

        check_identifiable(target, target.random_tests(np.random.default_rng(0), 3,
                                                        config.test_space),
                           locations=config.location_weight > 0)
    return target


def _legs_before(out: Path):
    """(wall seconds, where it ran) of a resumed study's earlier legs, from its
    summary.json ((0, None) without one): a resumed study adds them up."""
    if not (out / "summary.json").exists():
        return 0.0, None
    try:
        prev = json.loads((out / "summary.json").read_text())
        return float(prev.get("wall_seconds", 0.0)), prev.get("ran_on")
    except (ValueError, TypeError):
        return 0.0, None


def _write_figures_and_table(out: Path, summary: dict, target: Target, chains: dict, arms,
                             runs: int, n_tests: int, figures: bool) -> None:
    """Fig. 11 and the score-vs-error figure (if ``figures``) and table.md."""
    if figures:
        from ..inference.figures import fig11, fig_score_error
        fig11(out / "fig11_error.png", summary, target=target)
        fig_score_error(out / "score_vs_error.png", summary,
                        {arm: [chains[(arm, k)].records[:n_tests] for k in range(runs)]
                         for arm in arms})
    from ..artifacts import write_atomic
    write_atomic(out / "table.md", comparison_table(summary))


def _write_summary(out, target, chains, runs, n_tests, seed, config, arms, wall, where,
                   finished, preset=None) -> dict:
    arms_out = {}
    recs_of = lambda arm: [chains[(arm, k)].records[:n_tests] for k in range(runs)]
    for arm in arms:
        recs = recs_of(arm)
        diag = [diagnosis_of(rr) for rr in recs]
        spread = [spread_of_tests(target, [r["test"] for r in rr], config.test_space)
                  if rr else None for rr in recs]
        stalls = [stall_fraction(rr, config.stagnation) for rr in recs]
        arms_out[arm] = {
            "error": [[r["error"] for r in rr] for rr in recs],
            "error_normalised": [[r.get("error_normalised") for r in rr] for rr in recs],
            "error_paper": [[r.get("error_paper") for r in rr] for rr in recs],
            "heldout_mean": [[r.get("heldout_mean") for r in rr] for rr in recs],
            "similarity": [[(r.get("similarity") or {}).get("score") for r in rr]
                           for rr in recs],
            "reaction_rms": [[r["reaction_rms"] for r in rr] for rr in recs],
            "location_rms": [[r["location_rms"] for r in rr] for rr in recs],
            "generations": [[r["generations"] for r in rr] for rr in recs],
            "seconds": [[r["seconds"] for r in rr] for rr in recs],
            "networks_solved": [[r["networks_solved"] for r in rr] for rr in recs],
            "choice_seconds": [[r.get("choice_seconds") for r in rr] for rr in recs],
            "tests": [[r["test"] for r in rr] for rr in recs],
            "test_spread": spread,
            "stall_fraction": stalls,
            "diagnosis": {"spearman": [d["spearman"] for d in diag],
                          "top10_overlap": [d["top10_overlap"] for d in diag],
                          "spearman_mean": _mean_of([x for d in diag for x in d["spearman"]])},
            "edge_fraction_mean": _mean_of([x["edge_fraction"] for x in spread if x]),
            "repeat_fraction_mean": _mean_of([x["repeat_fraction"] for x in spread if x]),
            "stall_fraction_mean": _mean_of(stalls),
        }
    stats = summarize({a: arms_out[a]["error"] for a in arms}, n_tests)
    hm = {a: [[v for v in rr if v is not None] for rr in arms_out[a]["heldout_mean"]]
          for a in arms}
    mean_stats = summarize(hm, n_tests)
    best_by_arm = {}
    for arm in arms:
        finals = [(rr[-1]["error"], k, rr[-1]) for k, rr in enumerate(recs_of(arm)) if rr]
        if finals:
            e, k, rec = min(finals, key=lambda x: x[0])
            best_by_arm[arm] = {"run": k, "n_tests": rec["n_tests"], "error": e,
                                "rest": rec["best_rest"]}
    choosers = [a for a in arms if a != "random"]
    summary = {
        "target": target.name, "runs": int(runs), "n_tests": int(n_tests), "seed": int(seed),
        "arms": arms_out, "p_values": stats["p_values"],
        "se_separated": stats["se_separated"], "p_values_by_arm": stats["p_values_by_arm"],
        "se_separated_by_arm": stats["se_separated_by_arm"], "mean": stats["mean"],
        "se": stats["se"], "heldout_mean_error": mean_stats,
        "best_intelligent": best_by_arm.get(choosers[0]) if choosers else None,
        "best_by_arm": best_by_arm, "ran_on": where,
        "wall_seconds": float(wall), "finished": bool(finished), "config": config.to_dict(),
        "preset": preset,
        "disagreement": {"scaled": "|d_A - d_B|", "relative": "|d_A - d_B| / (|d_A| + |d_B|)/2"}[
            config.disagreement] + ", d = (reactions / s_F, input displacements / s_u), s = "
            "the target's RMS magnitudes over the tests so far",
        "first_cycle": "shared by every arm of a run (computed once)",
        "objective_error": {
            "normalised": "max over held-out tests of |d_model - d_target| / |d_target|, "
                          "d = (reactions / s_F, input displacements / s_u), s = the "
                          "target's RMS magnitudes over the held-out tests",
            "paper": "max over held-out tests of |dR| + |dx| (N + mm): reactions at all "
                     "grounded nodes, locations of all input nodes"}[config.objective],
        "units": explore_units(config.objective),      # issue 21
    }
    write_json(Path(out) / "summary.json", summary)
    return summary


def _config_of(args) -> tuple[EEAConfig, str]:
    """The preset's `EEAConfig` with the command line's overrides."""
    preset = getattr(args, "preset", None) or DEFAULT_PRESET
    config = default_config(preset)
    over = {}
    for opt, field in (("test_space", "test_space"), ("disagreement", "disagreement"),
                       ("refine", "refine"), ("population", "population"),
                       ("stagnation", "stagnation")):
        v = getattr(args, opt, None)
        if v is not None:
            over[field] = v
    if over:
        config = EEAConfig.from_dict({**config.to_dict(), **over})
    return config, preset


def _arms_of(args) -> tuple:
    """The study's arms: the choosers named by ``--chooser`` (default
    disagreement), then random."""
    named = list(getattr(args, "chooser", None) or ["disagreement"])
    return tuple(dict.fromkeys([a for a in named if a != "random"] + ["random"]))


def _report(name, summary, out) -> None:
    arms = [a for a in summary["arms"] if a != "random"]
    k = summary["n_tests"] - 1
    parts = []
    for a in arms + ["random"]:
        m = summary["mean"][a][k]
        p = (summary["p_values_by_arm"].get(a) or [None] * (k + 1))[k]
        parts.append(f"{a} {m:.3f}" + ("" if a == "random" else
                                        f" (p = {'n/a' if p is None else f'{p:.3g}'})"))
    print(f"{name}: {summary['runs']} runs x {summary['n_tests']} tests x {len(summary['arms'])} "
          f"arms in {summary['wall_seconds']:.0f} s; objective error after "
          f"{summary['n_tests']} tests: {', '.join(parts)}; results in {out}", file=sys.stderr)


def main(args) -> int:
    """Entry point of ``ti-tendon explore`` (see the module docstring)."""
    config, preset = _config_of(args)
    arms = _arms_of(args)
    n_targets = getattr(args, "targets", None)
    kw = dict(runs=args.runs, n_tests=args.tests, seed=args.seed, workers=args.workers,
              resume=args.resume, config=config, scheduler=getattr(args, "scheduler", None),
              force=bool(getattr(args, "force", False)), arms=arms, preset=preset)
    if n_targets:
        out = args.out or str(Path("results") / f"explore-generated-{args.seed}")
        from ..artifacts import check_output_dir, lock_output_dir
        check_output_dir(out)
        lock_output_dir(out)                   # another run in it: exit 2 (issue 21)
        summary = run_generated(int(n_targets), out=out, **kw)
        for name, s in summary["targets"].items():
            _report(name, s, Path(out) / name)
        return 0
    if args.target is None:
        raise StudyError("explore needs a TARGET or --targets N")
    target = load_target(args.target)
    out = args.out or str(Path("results") / f"explore-{target.name}")
    from ..artifacts import check_output_dir, lock_output_dir
    check_output_dir(out)                      # a file there: one line, exit 2, before any work
    lock_output_dir(out)                       # another run in it: exit 2 (issue 21)
    summary = run(target, out=out, **kw)
    _report(target.name, summary, out)
    return 0


def run_generated(n_targets: int, *, seed: int = 0, out=None, resume: bool = False,
                  **kw) -> dict:
    """The comparison over ``n_targets`` generated planar targets
    (`ti_tendon.inference.generate.generate_targets`, seed ``seed``): each
    target's file in ``OUT/targets/``, its study in ``OUT/<name>/`` (resumable
    one by one), and ``OUT/summary.json`` with every target's summary and the
    pooled statistics (the per-run errors of all targets together, each
    normalised by its target's mean random-arm error after the first test)."""
    from ..inference.generate import generate_targets

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = generate_targets(n_targets, seed, out / "targets")
    summaries, t0 = {}, time.perf_counter()
    for path in paths:
        target = load_target(path)
        summaries[target.name] = run(target, seed=seed, out=out / target.name, resume=resume,
                                     **kw)
    arms = list(next(iter(summaries.values()))["arms"]) if summaries else []
    n_tests = int(kw.get("n_tests", DEFAULT_TESTS))
    pooled = {a: [] for a in arms}
    for s in summaries.values():
        ref = s["mean"]["random"][0] or 1.0
        for a in arms:
            pooled[a] += [[e / ref for e in r] for r in s["arms"][a]["error"]]
    stats = summarize(pooled, n_tests)
    combined = {"targets": summaries, "target_files": [str(p) for p in paths],
                "seed": int(seed), "pooled": {"error": pooled, **stats},
                "wall_seconds": time.perf_counter() - t0,
                "finished": all(s["finished"] for s in summaries.values()),
                "units": {**explore_units(), "pooled": "1 (each target's error / its mean "
                          "random-arm error after the first test)"}}
    write_json(out / "summary.json", combined)
    from ..artifacts import write_atomic
    write_atomic(out / "table.md", pooled_table(combined))
    return combined

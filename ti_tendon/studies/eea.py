"""Study: estimation–exploration versus random testing (paper §II-E, Fig. 11) —
the thin runner behind ``ti-tendon explore``.

    ti-tendon explore TARGET [--runs 10] [--tests 20] [--seed S] [--workers N]
                     [--scheduler HOST:PORT] [--test-space declared|vertical]
                     [--disagreement scaled|relative] [--refine K] [--force]
                     [--out DIR] [--resume]

For each of ``runs`` runs and each arm (``intelligent``: the next test is the
candidate on which the two populations' best models disagree most;
``random``: a random test) an `ti_tendon.inference.eea.EEARun` performs
``tests`` cycles (test → restart → evolve to stagnation → objective error).
Run k of both arms shares its random streams (starting populations, first
test), so the arms are paired and their first cycle is identical: it is
computed once and given to both arms.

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

import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..checkpoint import fingerprint, load_study_checkpoint, save_study_checkpoint
from ..errors import StudyError
from ..inference.eea import ARMS, EEAConfig, EEARun, make_heldout, spread_of_tests
from ..inference.lattice import build_lattice
from ..inference.targets import Target, load_target
from ..io import write_json
from ..pool import drive, open_pool, report, sigterm_as_interrupt

DEFAULT_RUNS = 10
DEFAULT_TESTS = 20

__all__ = ["DEFAULT_RUNS", "DEFAULT_TESTS", "StudyError", "cycle_task", "default_config",
           "main", "run", "run_one", "summarize", "welch_less"]


def default_config() -> EEAConfig:
    """The settings of ``ti-tendon explore`` (the paper's; see `EEAConfig`)."""
    return EEAConfig()


def run_name(arm: str, k: int) -> str:
    return f"{arm}_{k:02d}"


# ---- one cycle (in a worker, on a cluster or in-process) ---------------------------------
_CONTEXT = {}            # per process: (target, lattice, held-out) by target text and seed
_REFERENCE: dict = {}   # the same key → `target_reference` of its held-out tests


def target_payload(target: Target) -> dict:
    """What a task needs to rebuild the target anywhere: its file's text."""
    text = Path(target.source).read_text() if target.source else None
    key = hashlib.sha256(text.encode()).hexdigest()[:16] if text else f"mem-{id(target)}"
    if text is None:
        _CONTEXT[("target", key)] = target          # in-memory targets: this process only
    return {"key": key, "name": target.name, "source": target.source, "text": text}


def _target(payload: dict) -> Target:
    got = _CONTEXT.get(("target", payload["key"]))
    if got is None:
        import tomllib

        from ..inference.targets import target_from_model
        from ..io import model_from_dict

        if payload["text"] is None:
            raise StudyError("a target built in memory cannot be sent to worker processes: "
                             "use workers=1 or a target file")
        model = model_from_dict(tomllib.loads(payload["text"]), payload["source"])
        got = _CONTEXT[("target", payload["key"])] = target_from_model(model, payload["name"])
    return got


def _context(spec: dict, config: EEAConfig):
    key = (spec["target"]["key"], int(spec["seed"]), config.heldout, config.test_space)
    if key not in _CONTEXT:
        target = _target(spec["target"])
        _CONTEXT[key] = (target, build_lattice(target),
                         make_heldout(target, spec["seed"], config.heldout, config.test_space))
    return _CONTEXT[key]


def cycle_task(spec: dict, state):
    """One cycle of one run: ``state`` (meta, arrays) of its checkpoint or None
    (a fresh run).  Returns (meta, arrays, record).  Progress goes to
    `ti_tendon.pool.report`."""
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    config = EEAConfig.from_dict(spec["config"])
    target, lattice, heldout = _context(spec, config)
    arm, k = spec["arm"], int(spec["run"])
    if state is None:
        run = EEARun.start(target, lattice, config, arm, spec["seed"], k, heldout)
    else:
        run = EEARun.from_state_dict(target, lattice, heldout, state[0], state[1])

    def tick(r, gens):
        if gens % 10 == 0:
            report(("gen", arm, k, r.n_tests, gens, [p.stagnant for p in r.pops]))

    rec = run.cycle(on_generation=tick)
    from ..inference.canonical import lattice_similarity, target_reference  # docs/canonical.md
    key = (spec["target"]["key"], int(spec["seed"]), config.heldout, config.test_space)
    if key not in _REFERENCE:   # the target's canonical form: once per held-out set
        _REFERENCE[key] = target_reference(target, heldout.tests)
    rec["similarity"] = lattice_similarity(lattice, rec["best_rest"], target, heldout.tests,
                                           reference=_REFERENCE[key])
    meta, arrays = run.state_dict()
    return meta, arrays, rec


def _ident(target: Target, spec: dict) -> dict:
    return {"target": target.name, "fingerprint": fingerprint(target.model),
            "arm": spec["arm"], "run": int(spec["run"]), "seed": int(spec["seed"]),
            "config": spec["config"]}


class _Chain:
    """One run of one arm, as the driver sees it: its spec, latest state and files."""

    def __init__(self, target, spec):
        self.spec = spec
        self.ident = _ident(target, spec)
        folder = Path(spec["out"]) / "runs"
        self.ckpt = folder / f"{run_name(spec['arm'], spec['run'])}.npz"
        self.json = folder / f"{run_name(spec['arm'], spec['run'])}.json"
        self.state = None
        self.records = []
        if spec.get("resume") and self.ckpt.exists():
            meta, arrays = load_study_checkpoint(self.ckpt, self.ident, what="study")
            self.state = (meta["run"], arrays)
            self.records = list(meta["run"]["records"])

    @property
    def done(self) -> int:
        return len(self.records)

    def save(self, meta, arrays) -> None:
        self.state = (meta, arrays)
        self.records = list(meta["records"])
        save_study_checkpoint(self.ckpt, self.ident, {"run": meta}, arrays)
        write_json(self.json, {"ident": self.ident, "records": self.records})


def run_one(spec: dict, target: Target | None = None, report=None) -> list:
    """Run (or resume) one run of one arm in this process, writing its
    checkpoint after every cycle; returns its records (one per test).

    ``spec``: target (path or payload), arm, run, seed, tests, config (dict),
    out, resume.  ``report(msg)`` receives progress tuples."""
    from .. import pool as _pool

    target = target or load_target(spec["target"])
    spec = {**spec, "target": target_payload(target)}
    chain = _Chain(target, spec)
    prev, _pool._SINK = _pool._SINK, report
    try:
        while chain.done < int(spec["tests"]):
            meta, arrays, rec = cycle_task(spec, chain.state)
            chain.save(meta, arrays)
            if report is not None:
                report(("cycle", spec["arm"], int(spec["run"]), len(chain.records),
                        rec["error"], rec["seconds"]))
    finally:
        _pool._SINK = prev
    return chain.records[: int(spec["tests"])]


# ---- the study --------------------------------------------------------------------
def run(target, *, runs: int = DEFAULT_RUNS, n_tests: int = DEFAULT_TESTS, seed: int = 0,
        workers: int | None = None, out=None, resume: bool = False,
        config: EEAConfig | None = None, progress: bool = True, figures: bool = True,
        arms=ARMS, scheduler: str | None = None, force: bool = False) -> dict:
    """Run (or resume) the study; returns the summary (also in summary.json).

    ``target``: a `Target`, a bundled name or a target file.  ``workers``: the
    number of local processes (default: as many as CPUs, at most one per run;
    1 runs in this process); ``scheduler``: a Dask scheduler address instead.
    ``force``: skip the identifiability check."""
    if not isinstance(target, Target):
        target = load_target(target)
    if target.random is None:
        raise StudyError(f"{target.source}: estimation–exploration draws random tests, but "
                         "[inference] declares no 'random' tests")
    config = config or default_config()
    if not force:
        from ..inference.identify import check_identifiable

        check_identifiable(target, target.random_tests(np.random.default_rng(0), 3,
                                                        config.test_space),
                           locations=config.location_weight > 0)
    out = Path(out) if out is not None else Path("results") / f"explore-{target.name}"
    ncpu = os.cpu_count() or 1
    n_chains = runs * len(arms)
    workers = max(1, min(workers or ncpu, n_chains))
    if (workers > 1 or scheduler) and not target.source:
        raise StudyError("a target built in memory cannot be sent to worker processes: "
                         "use workers=1 or a target file")
    remote = open_pool(scheduler=scheduler) if scheduler else None   # connect before any work
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        for pattern in ("*.npz", "*.json"):
            for old in (out / "runs").glob(pattern) if (out / "runs").exists() else ():
                old.unlink()
    payload = target_payload(target)
    specs = [{"target": payload, "arm": arm, "run": k, "seed": int(seed), "tests": int(n_tests),
              "config": config.to_dict(), "out": str(out), "resume": bool(resume)}
             for k in range(runs) for arm in arms]
    chains = {(s["arm"], s["run"]): _Chain(target, s) for s in specs}
    where = f"scheduler {scheduler}" if scheduler else f"{workers} worker(s)"

    # a resumed study adds the wall time of the legs before it (summary.json)
    wall_before, where_before = 0.0, None
    if resume and (out / "summary.json").exists():
        try:
            prev = json.loads((out / "summary.json").read_text())
            wall_before = float(prev.get("wall_seconds", 0.0))
            where_before = prev.get("ran_on")
        except (ValueError, TypeError):
            pass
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
                              time.perf_counter() - t0, where, finished=finished)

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

    initial = []
    for k in range(runs):
        fresh = [arm for arm in arms if chains[(arm, k)].done == 0]
        if len(arms) > 1 and len(fresh) == len(arms) and n_tests > 0:
            initial.append((("shared", k), cycle_task, (chains[(arms[0], k)].spec, None)))
        else:
            for arm in arms:
                initial += next_of((arm, k))
    try:
        with sigterm_as_interrupt():
            drive(remote or open_pool(workers, on_message=on_msg), initial, on_result, on_msg)
    finally:
        bar.close()
    summary = summary_now(finished=True)
    if figures:
        from ..inference.figures import fig11
        fig11(out / "fig11_error.png", summary, target=target)
    return summary


def welch_less(a, b) -> float | None:
    """One-sided Welch t-test p-value for mean(a) < mean(b) (None if undefined)."""
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return None
    scale = max(np.abs(a).max(), np.abs(b).max(), 1e-300)
    if np.ptp(a) <= 1e-12 * scale and np.ptp(b) <= 1e-12 * scale:
        return None   # no spread in either arm: the t statistic is undefined
    with np.errstate(all="ignore"):
        p = stats.ttest_ind(a, b, equal_var=False, alternative="less").pvalue
    p = float(p)
    return p if np.isfinite(p) else None


def summarize(errors: dict, n_tests: int) -> dict:
    """Means, standard errors and per-test-count p-values from {arm: [[per run]]};
    ``se_separated[k]``: the paper's criterion after k + 1 tests — the
    intelligent mean + SE lies below the random mean − SE."""
    out = {"mean": {}, "se": {}, "p_values": [], "se_separated": []}
    for arm, runs in errors.items():
        mean, se = [], []
        for k in range(n_tests):
            v = np.array([r[k] for r in runs if len(r) > k], float)
            mean.append(float(v.mean()) if len(v) else None)
            se.append(float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None)
        out["mean"][arm], out["se"][arm] = mean, se
    if "intelligent" in errors and "random" in errors:
        for k in range(n_tests):
            a = [r[k] for r in errors["intelligent"] if len(r) > k]
            b = [r[k] for r in errors["random"] if len(r) > k]
            out["p_values"].append(welch_less(a, b))
            mi, si = out["mean"]["intelligent"][k], out["se"]["intelligent"][k]
            mr, sr = out["mean"]["random"][k], out["se"]["random"][k]
            out["se_separated"].append(None if None in (mi, si, mr, sr)
                                       else bool(mi + si < mr - sr))
    return out


def _write_summary(out, target, chains, runs, n_tests, seed, config, arms, wall, where,
                   finished) -> dict:
    arms_out = {}
    recs_of = lambda arm: [chains[(arm, k)].records[:n_tests] for k in range(runs)]
    for arm in arms:
        recs = recs_of(arm)
        arms_out[arm] = {
            "error": [[r["error"] for r in rr] for rr in recs],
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
            "test_spread": [spread_of_tests(target, [r["test"] for r in rr],
                                            config.test_space) if rr else None
                            for rr in recs],
        }
    stats = summarize({a: arms_out[a]["error"] for a in arms}, n_tests)
    hm = {a: [[v for v in rr if v is not None] for rr in arms_out[a]["heldout_mean"]]
          for a in arms}
    mean_stats = summarize(hm, n_tests)
    best = None
    if "intelligent" in arms_out:
        finals = [(rr[-1]["error"], k, rr[-1]) for k, rr in enumerate(recs_of("intelligent"))
                  if rr]
        if finals:
            e, k, rec = min(finals, key=lambda x: x[0])
            best = {"run": k, "n_tests": rec["n_tests"], "error": e, "rest": rec["best_rest"]}
    summary = {
        "target": target.name, "runs": int(runs), "n_tests": int(n_tests), "seed": int(seed),
        "arms": arms_out, "p_values": stats["p_values"],
        "se_separated": stats["se_separated"], "mean": stats["mean"],
        "se": stats["se"], "heldout_mean_error": mean_stats, "best_intelligent": best, "ran_on": where,
        "wall_seconds": float(wall), "finished": bool(finished), "config": config.to_dict(),
        "disagreement": {"scaled": "|d_A - d_B|", "relative": "|d_A - d_B| / (|d_A| + |d_B|)/2"}[
            config.disagreement] + ", d = (reactions / s_F, input displacements / s_u), s = "
            "the target's RMS magnitudes over the tests so far",
        "first_cycle": "shared by both arms of a run (computed once)",
        "objective_error": "max over held-out tests of |d_model - d_target| / |d_target|, "
                           "d = (reactions / s_F, input displacements / s_u), s = the "
                           "target's RMS magnitudes over the held-out tests",
    }
    write_json(Path(out) / "summary.json", summary)
    return summary


def main(args) -> int:
    """Entry point of ``ti-tendon explore`` (see the module docstring)."""
    target = load_target(args.target)
    out = args.out or str(Path("results") / f"explore-{target.name}")
    from ..artifacts import check_output_dir
    check_output_dir(out)                      # a file there: one line, exit 2, before any work
    over = {}
    for opt, field in (("test_space", "test_space"), ("disagreement", "disagreement"),
                       ("refine", "refine")):
        v = getattr(args, opt, None)
        if v is not None:
            over[field] = v
    config = default_config()
    if over:
        config = EEAConfig.from_dict({**config.to_dict(), **over})
    summary = run(target, runs=args.runs, n_tests=args.tests, seed=args.seed,
                  workers=args.workers, out=out, resume=args.resume, config=config,
                  scheduler=getattr(args, "scheduler", None),
                  force=bool(getattr(args, "force", False)))
    mi, mr = summary["mean"]["intelligent"][-1], summary["mean"]["random"][-1]
    p = summary["p_values"][-1] if summary["p_values"] else None
    print(f"{target.name}: {summary['runs']} + {summary['runs']} runs x {summary['n_tests']} "
          f"tests in {summary['wall_seconds']:.0f} s; objective error after "
          f"{summary['n_tests']} tests: intelligent {mi:.3f}, random {mr:.3f} "
          f"(p = {'n/a' if p is None else f'{p:.3g}'}); results in {out}", file=sys.stderr)
    return 0

"""Study: estimation–exploration versus random testing (paper §II-E, Fig. 11) —
the thin runner behind ``ti-tendon explore``.

    ti-tendon explore TARGET [--runs 10] [--tests 20] [--seed S] [--workers N]
                     [--out DIR] [--resume]

For each of ``runs`` runs and each arm (``intelligent``: the next test is the
candidate on which the two populations' best models disagree most;
``random``: a random test) an `ti_tendon.inference.eea.EEARun` performs
``tests`` cycles (test → restart → evolve to stagnation → objective error).
Run k of both arms shares its random streams (starting populations, first
test), so the arms are paired.  Runs go to ``workers`` processes (spawn; each
initialises Taichi itself), longest-first in the order run 0 intelligent, run 0
random, run 1 intelligent, ...

Output folder (default ``results/explore-TARGET``), every file written
atomically:

* ``runs/<arm>_<kk>.npz`` — the run's checkpoint after every cycle (RNG
  states, populations with their warm-start states, tests, observations,
  records); ``--resume`` continues every run from its checkpoint and ends
  exactly where the uninterrupted study ends;
* ``runs/<arm>_<kk>.json`` — the run's records so far (human-readable);
* ``summary.json`` — ``{"target", "runs", "arms": {"intelligent": {"error":
  [[per run, after each test]], ...}, "random": {...}}, "p_values": [per test
  count]}`` plus means, standard errors, timings and the configuration;
  ``p_values[k]`` is Welch's t-test (one-sided: intelligent < random) on the
  errors after k + 1 tests (null where undefined);
* ``fig11_error.png`` — mean ± SE of the objective error versus the number of
  tests for both arms (solid: intelligent, dashed: random; stars where
  p < 0.05), beside the target and the best intelligent model under one test.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..inference.eea import ARMS, EEAConfig, EEARun, make_heldout
from ..inference.ga import load_checkpoint, save_checkpoint
from ..inference.lattice import build_lattice
from ..inference.targets import Target, load_target
from ..io import model_to_toml, write_json
from ..model import ModelError

CHECKPOINT_VERSION = 1
DEFAULT_RUNS = 10
DEFAULT_TESTS = 20


class StudyError(Exception):
    """A problem with the study's inputs (one line; exit status 2 from the CLI)."""


def default_config() -> EEAConfig:
    """The settings of ``ti-tendon explore`` (the paper's; see `EEAConfig`)."""
    return EEAConfig()


def _fingerprint(target: Target) -> str:
    import hashlib
    return hashlib.sha256(model_to_toml(target.model).encode()).hexdigest()[:16]


def run_name(arm: str, k: int) -> str:
    return f"{arm}_{k:02d}"


# ---- one run (in a worker process or in-process) -------------------------------------
_QUEUE = None


def _init_worker(queue) -> None:
    global _QUEUE
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    _QUEUE = queue
    _exit_with_parent()


def _exit_with_parent(poll_s: float = 2.0) -> None:
    """End this worker when the study process is gone (killed with SIGKILL, say),
    so no orphan keeps computing; its last checkpoint is already on disk."""
    import threading

    parent = os.getppid()

    def watch():
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _report(msg) -> None:
    if _QUEUE is not None:
        _QUEUE.put(msg)


def run_one(spec: dict, target: Target | None = None, report=None) -> list:
    """Run (or resume) one run of one arm; returns its records (one per test).

    ``spec``: target (path), arm, run, seed, tests, config (dict), out,
    resume.  ``report(msg)`` receives progress tuples (default: the worker's
    queue)."""
    report = report or _report
    target = target or load_target(spec["target"])
    config = EEAConfig(**{k: tuple(v) if isinstance(v, list) else v
                          for k, v in spec["config"].items()})
    lattice = build_lattice(target)
    heldout = make_heldout(target, spec["seed"], config.heldout)
    arm, k, n_tests = spec["arm"], int(spec["run"]), int(spec["tests"])
    folder = Path(spec["out"]) / "runs"
    ckpt = folder / f"{run_name(arm, k)}.npz"
    ident = {"target": target.name, "fingerprint": _fingerprint(target), "arm": arm, "run": k,
             "seed": int(spec["seed"]), "config": config.to_dict()}
    run = None
    if spec.get("resume") and ckpt.exists():
        try:
            meta, arrays = load_checkpoint(ckpt)
        except Exception as exc:    # noqa: BLE001 — a damaged file is the user's problem
            raise StudyError(f"{ckpt}: cannot read the checkpoint ({exc})") from None
        if meta.get("version") != CHECKPOINT_VERSION or meta.get("ident") != ident:
            raise StudyError(f"{ckpt}: the checkpoint is for another study (target, seed or "
                             "settings differ); use another --out or drop --resume")
        run = EEARun.from_state_dict(target, lattice, heldout, meta["run"], arrays)
    if run is None:
        run = EEARun.start(target, lattice, config, arm, spec["seed"], k, heldout)

    def tick(r, gens):
        if gens % 10 == 0:
            report(("gen", arm, k, r.n_tests, gens, [p.stagnant for p in r.pops]))

    while run.n_tests < n_tests:
        rec = run.cycle(on_generation=tick)
        meta, arrays = run.state_dict()
        save_checkpoint(ckpt, {"version": CHECKPOINT_VERSION, "ident": ident, "run": meta},
                        arrays)
        write_json(folder / f"{run_name(arm, k)}.json",
                   {"ident": ident, "records": run.records})
        report(("cycle", arm, k, run.n_tests, rec["error"], rec["seconds"]))
    return run.records[:n_tests]


# ---- the study --------------------------------------------------------------------
def run(target, *, runs: int = DEFAULT_RUNS, n_tests: int = DEFAULT_TESTS, seed: int = 0,
        workers: int | None = None, out=None, resume: bool = False,
        config: EEAConfig | None = None, progress: bool = True, figures: bool = True,
        arms=ARMS) -> dict:
    """Run (or resume) the study; returns the summary (also in summary.json).

    ``target``: a `Target`, a bundled name or a target file.  ``workers``: the
    number of processes (default: as many as CPUs, at most one per run; 1 runs
    in this process)."""
    if not isinstance(target, Target):
        try:
            target = load_target(target)
        except ModelError as exc:
            raise StudyError(str(exc)) from None
    if target.random is None:
        raise StudyError(f"{target.source}: estimation–exploration draws random tests, but "
                         "[inference] declares no 'random' tests")
    config = config or default_config()
    out = Path(out) if out is not None else Path("results") / f"explore-{target.name}"
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        for pattern in ("*.npz", "*.json"):
            for old in (out / "runs").glob(pattern) if (out / "runs").exists() else ():
                old.unlink()
    specs = [{"target": target.source, "arm": arm, "run": k, "seed": int(seed),
              "tests": int(n_tests), "config": config.to_dict(), "out": str(out),
              "resume": bool(resume)} for k in range(runs) for arm in arms]
    ncpu = os.cpu_count() or 1
    workers = max(1, min(workers or ncpu, len(specs)))
    if workers > 1 and not target.source:
        raise StudyError("a target built in memory cannot be sent to worker processes: "
                         "use workers=1 or a target file")

    t0 = time.perf_counter()
    done0 = _cycles_done(out, specs) if resume else 0
    from tqdm import tqdm

    bar = tqdm(total=len(specs) * n_tests, initial=done0, desc=f"explore {target.name}",
               unit="test", file=sys.stderr, disable=not progress, dynamic_ncols=True)
    state = {}

    def on_msg(msg):
        kind, arm, k = msg[:3]
        if kind == "cycle":
            bar.update(1)
            state[(arm, k)] = f"{arm[0]}{k}: {msg[3]} tests err {msg[4]:.3f}"
            _write_summary(out, target, specs, runs, n_tests, seed, config, arms,
                           time.perf_counter() - t0, workers, finished=False)
        else:
            state[(arm, k)] = f"{arm[0]}{k}: test {msg[3]} gen {msg[4]}"
        bar.set_postfix_str(" | ".join(state[key] for key in sorted(state)[-4:]), refresh=True)

    import signal

    def on_term(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")   # unwinds through the pool's cleanup

    import threading

    in_main = threading.current_thread() is threading.main_thread()   # signals need it
    previous = signal.signal(signal.SIGTERM, on_term) if in_main else None
    try:
        if workers == 1:
            for spec in specs:
                run_one(spec, target, report=on_msg)
        else:
            _run_pool(specs, workers, on_msg)
    finally:
        bar.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    summary = _write_summary(out, target, specs, runs, n_tests, seed, config, arms,
                             time.perf_counter() - t0, workers, finished=True)
    if figures:
        fig11(out / "fig11_error.png", summary, target=target)
    return summary


def _run_pool(specs, workers, on_msg) -> None:
    """Run the specs in ``workers`` spawned processes (a worker that dies raises
    `BrokenProcessPool` here rather than hanging the study)."""
    import multiprocessing as mp
    import queue as _queue
    from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    # one solver thread per worker: the workers already fill the cores
    env = {"TI_SKIP_VERSION_CHECK": "ON", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "TI_TENDON_CPU_THREADS": "1"}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)          # inherited by the workers (started as jobs are submitted)
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(q,))

    def drain(timeout):
        try:
            on_msg(q.get(timeout=timeout) if timeout else q.get_nowait())
            return True
        except _queue.Empty:
            return False

    try:
        futures = [pool.submit(run_one, spec) for spec in specs]
        while True:
            done, rest = wait(futures, timeout=0, return_when=FIRST_EXCEPTION)
            if any(f.exception() is not None for f in done if f.done()) or not rest:
                break
            drain(0.5)
        while drain(0):              # what is left in the queue
            pass
        for f in futures:
            f.result()               # re-raises a worker's exception
    except BaseException:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()        # our own workers, by handle
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _records(out, spec) -> list:
    path = Path(out) / "runs" / f"{run_name(spec['arm'], spec['run'])}.json"
    if not path.exists():
        return []
    try:
        return json.loads(path.read_text())["records"][: spec["tests"]]
    except (ValueError, KeyError):
        return []


def _cycles_done(out, specs) -> int:
    return sum(len(_records(out, s)) for s in specs)


def welch_less(a, b) -> float | None:
    """One-sided Welch t-test p-value for mean(a) < mean(b) (None if undefined)."""
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return None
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


def _write_summary(out, target, specs, runs, n_tests, seed, config, arms, wall, workers,
                   finished) -> dict:
    arms_out = {}
    for arm in arms:
        recs = [_records(out, s) for s in specs if s["arm"] == arm]
        arms_out[arm] = {
            "error": [[r["error"] for r in rr] for rr in recs],
            "heldout_mean": [[r.get("heldout_mean") for r in rr] for rr in recs],
            "reaction_rms": [[r["reaction_rms"] for r in rr] for rr in recs],
            "location_rms": [[r["location_rms"] for r in rr] for rr in recs],
            "generations": [[r["generations"] for r in rr] for rr in recs],
            "seconds": [[r["seconds"] for r in rr] for rr in recs],
            "networks_solved": [[r["networks_solved"] for r in rr] for rr in recs],
            "choice_seconds": [[r.get("choice_seconds") for r in rr] for rr in recs],
            "tests": [[r["test"] for r in rr] for rr in recs],
        }
    stats = summarize({a: arms_out[a]["error"] for a in arms}, n_tests)
    hm = {a: [[v for v in rr if v is not None] for rr in arms_out[a]["heldout_mean"]]
          for a in arms}
    mean_stats = summarize(hm, n_tests)
    best = None
    if "intelligent" in arms_out:
        finals = [(rr[-1]["error"], s["run"], rr[-1]) for s in specs
                  if s["arm"] == "intelligent" for rr in [_records(out, s)] if rr]
        if finals:
            e, k, rec = min(finals, key=lambda x: x[0])
            best = {"run": k, "n_tests": rec["n_tests"], "error": e, "rest": rec["best_rest"]}
    summary = {
        "target": target.name, "runs": int(runs), "n_tests": int(n_tests), "seed": int(seed),
        "arms": arms_out, "p_values": stats["p_values"],
        "se_separated": stats["se_separated"], "mean": stats["mean"],
        "se": stats["se"], "heldout_mean_error": mean_stats, "best_intelligent": best, "workers": int(workers),
        "wall_seconds": float(wall), "finished": bool(finished), "config": config.to_dict(),
        "objective_error": "max over held-out tests of |d_model - d_target| / |d_target|, "
                           "d = (reactions / s_F, input displacements / s_u), s = the "
                           "target's RMS magnitudes over the held-out tests",
    }
    write_json(Path(out) / "summary.json", summary)
    return summary


# ---- the figure -------------------------------------------------------------------
def fig11(path, summary: dict, target: Target | None = None) -> None:
    """Mean ± SE of the objective error vs number of tests, both arms (paper
    Fig. 11); with ``target``, a side panel draws the target and the best
    intelligent model (the paper's inset) under the same test."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io import write_atomic

    best = summary.get("best_intelligent")
    side = target is not None and best is not None
    fig = plt.figure(figsize=(10.0 if side else 7.0, 4.8))
    gs = fig.add_gridspec(2, 2 if side else 1, width_ratios=[2.4, 1] if side else [1])
    ax = fig.add_subplot(gs[:, 0])
    styles = {"intelligent": dict(ls="-", color="tab:red", label="intelligent tests (EEA)"),
              "random": dict(ls="--", color="tab:blue", label="random tests")}
    for arm, st in styles.items():
        if arm not in summary["mean"]:
            continue
        m = np.array([np.nan if v is None else v for v in summary["mean"][arm]], float)
        s = np.array([np.nan if v is None else v for v in summary["se"][arm]], float)
        x = np.arange(1, len(m) + 1)
        counts = [sum(len(r) > k for r in summary["arms"][arm]["error"]) for k in range(len(m))]
        counts = [c for c in counts if c]
        n = (f"{min(counts)}" if min(counts) == max(counts) else
             f"{max(counts)} → {min(counts)}") if counts else "0"
        ax.plot(x, m, marker="o", ms=3, **{**st, "label": f"{st['label']}, n = {n} runs"})
        ax.fill_between(x, m - np.nan_to_num(s), m + np.nan_to_num(s), color=st["color"],
                        alpha=0.18, lw=0)
        hm = (summary.get("heldout_mean_error") or {}).get("mean", {}).get(arm)
        if hm:
            ax.plot(x, [np.nan if v is None else v for v in hm], ls=":", lw=1.2,
                    color=st["color"], label="  its mean over the held-out tests")
    pv = summary.get("p_values") or []
    sig = [k + 1 for k, p in enumerate(pv) if p is not None and p < 0.05]
    if sig:
        top = np.nanmax([np.nan if v is None else v for a in summary["mean"]
                         for v in summary["mean"][a]])
        ax.plot(sig, [top * 1.05] * len(sig), "k*", ms=7,
                label="p < 0.05 (Welch, one-sided)")
    ax.set_xlabel("number of tests on the target")
    ax.set_ylabel("objective error (max over held-out tests)")
    ax.set_title(f"{summary['target']}: intelligent vs random tests "
                 f"(mean ± SE over runs)", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    if side:
        try:
            _side(fig, gs, target, best)
        except Exception as exc:   # noqa: BLE001 — the side panel is decoration
            print(f"ti-tendon explore: no network panel ({exc})", file=sys.stderr)
    import io as _io
    buf = _io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=130)
    plt.close(fig)
    write_atomic(path, buf.getvalue())


def _side(fig, gs, target, best) -> None:
    from ..inference.draw import draw_network
    from ..solver import solve

    lattice = build_lattice(target)
    rest = np.asarray(best["rest"], float)
    test = target.random_tests(np.random.default_rng(0), 1)
    tres = target.solve(test)
    ax_t = fig.add_subplot(gs[0, 1])
    draw_network(ax_t, tres.positions[0], target.model.ends, tres.tension_internal[0],
                 fixed=target.grounded_index, inputs=target.input_index, forces=test[0],
                 title="target")
    res = solve(lattice.model, rest_length=rest[None], loads=lattice.loads(test), tol=1e-6,
                max_iter=20000)
    ax_b = fig.add_subplot(gs[1, 1])
    draw_network(ax_b, res.positions[0], lattice.model.ends, res.tension_internal[0],
                 fixed=lattice.grounded_index, inputs=lattice.input_index, forces=test[0],
                 title=f"best EEA model (run {best['run']}, {best['n_tests']} tests, "
                       f"error {best['error']:.2f})")
    for a in (ax_t, ax_b):
        a.title.set_fontsize(8)


# ---- CLI ----------------------------------------------------------------------------
def main(args) -> int:
    """Entry point of ``ti-tendon explore`` (see the module docstring)."""
    from ..cli import UsageError

    try:
        target = load_target(args.target)
    except ModelError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or str(Path("results") / f"explore-{target.name}")
    try:
        summary = run(target, runs=args.runs, n_tests=args.tests, seed=args.seed,
                      workers=args.workers, out=out, resume=args.resume)
    except (StudyError, ModelError) as exc:
        raise UsageError(str(exc)) from None
    mi, mr = summary["mean"]["intelligent"][-1], summary["mean"]["random"][-1]
    p = summary["p_values"][-1] if summary["p_values"] else None
    print(f"{target.name}: {summary['runs']} + {summary['runs']} runs x {summary['n_tests']} "
          f"tests in {summary['wall_seconds']:.0f} s; objective error after "
          f"{summary['n_tests']} tests: intelligent {mi:.3f}, random {mr:.3f} "
          f"(p = {'n/a' if p is None else f'{p:.3g}'}); results in {out}", file=sys.stderr)
    return 0

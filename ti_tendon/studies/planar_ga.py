"""Study: planar topology inference by genetic algorithm (paper §II-B, §II-D,
Figs. 5, 8, 9) — the thin runner behind ``ti-tendon infer``.

    ti-tendon infer TARGET --tests systematic|random --n-tests N [--seed S]
                    [--out DIR] [--resume] [--refine K] [--force]
                    [--seeds S1 S2 ... [--workers N | --scheduler HOST:PORT]]

TARGET is a bundled target (``a``, ``winslow``) or a target file (a model file
with an ``[inference]`` section, see `ti_tendon.inference.targets`).  The run:

1. draws the test sequence from the seed (systematic: the target's systematic
   tests in order, the first N; random: N tests drawn one by one) and 100
   held-out random tests from an independent stream, and runs them all on the
   target (the "black box": reactions at its grounded nodes);
2. evolves a population of 5 x 5 lattices (`ti_tendon.inference.ga.PlanarGA`)
   on the first test until the best fitness is stagnant for 50 generations,
   then adds the next test, and so on until N tests have been used;
3. after every test: writes the best model as a model file
   (``best_after_test_KK.toml``), computes its error on the held-out tests
   (ε = ½ mean ε_p + ½ max ε_p, i.e. 1 − its fitness on them; and the mean
   ε_p), updates ``summary.json`` (``target``, ``seed``, ``tests``, and per test
   ``best_fitness``, ``evaluations`` (cumulative), ``heldout_error``,
   ``heldout_mean_error``, ``similarity`` (the best model's canonical form vs
   the target's on the held-out tests: score, matched, missing and extra
   strings, see docs/canonical.md), ``generations``; plus timings and the GA
   settings)
   and writes the checkpoint (``checkpoint.npz``), all atomically;
4. at the end writes ``fig_networks.png``, ``fig_fitness.png`` and
   ``evolution.rrd`` (Rerun: the best network of every generation on the
   ``generation`` timeline, and the best fitness).

``--resume`` restarts from the checkpoint after the last completed test and ends
exactly where the uninterrupted run with the same seed ends (the RNG state,
population, warm-start states and history are in the checkpoint, and the test
sequence is re-drawn from the seed and checked against it).

``--seeds`` runs several seeds side by side (`run_seeds`): one test of one
seed per task on local worker processes or a Dask cluster (`ti_tendon.pool`),
every file written by this process into ``DIR/seed_S`` (each exactly what
`run` writes for that seed) plus ``DIR/seeds.json``.

Random streams: ``SeedSequence(seed).spawn(3)`` → GA, test sequence, held-out
tests (`ti_tendon.inference.streams`).  Evaluations are network simulations (one lattice under one test).  The
GA settings are `GAConfig`'s defaults, overridden by the target's
``[inference] ga`` table.  Results and figures of the bundled runs:
docs/inference.md.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ..checkpoint import fingerprint, load_study_checkpoint, save_study_checkpoint
from .units import INFER as INFER_UNITS
from ..errors import StudyError
from ..inference.config import GAConfig
from ..inference.fitness import evaluate, total_error
from ..inference.ga import PlanarGA
from ..inference.lattice import build_lattice
from ..inference.streams import (DEFAULT_HELDOUT, DEFAULT_RANDOM_TESTS, infer_heldout,
                                 infer_sequence)
from ..inference.targets import Target, load_target, target_from_payload, target_payload
from ..artifacts import write_atomic, write_json
from ..model_file import model_to_toml

CHECKPOINT = "checkpoint.npz"
N_HELDOUT = DEFAULT_HELDOUT
HELDOUT_SOLVE = dict(max_iter=5000, tol=1e-5)   # held-out check of the best model

__all__ = ["CHECKPOINT", "GARun", "StudyError", "best_model_text", "main", "one_test_task", "run",
           "run_seeds", "write_recording"]


def best_model_text(lattice, target: Target, rest, *, n_tests: int, fitness: float,
                    heldout: float | None, seed: int) -> str:
    """A model file for a best lattice (loadable with `ti_tendon.load`)."""
    model = lattice.with_rest_lengths(rest)
    model.extras["lattice"] = {
        "target": target.name, "rows": lattice.n, "cols": lattice.n,
        "inputs": [model.node_names[i] for i in lattice.input_index],
        "grounded": [model.node_names[i] for i in lattice.grounded_index],
        "n_tests": int(n_tests), "fitness": float(fitness), "seed": int(seed),
        **({"heldout_error": float(heldout)} if heldout is not None else {}),
    }
    present = int(((rest / lattice.span) <= 1.0 + 1e-12).sum())
    header = (f"Best 5x5 lattice for target {target.name!r} after {n_tests} test(s) "
              f"(seed {seed}).\nfitness {fitness:.6f}"
              + (f", held-out error {heldout:.6f}" if heldout is not None else "")
              + f"; {present} of {lattice.n_links} links no longer than their span.\n"
              "Written by ti-tendon infer; inputs and grounded nodes are listed in [lattice].")
    return model_to_toml(model, rest_length=rest, loads=np.zeros((model.n_user_nodes, 3)),
                         header=header)


class GARun:
    """One run's data and state, shared by `run` (in this process) and
    `one_test_task` (one test in a pool worker): the tests, held-out tests and the
    target's responses (from the seed), the `PlanarGA`, the study record ``st``
    and the per-test best models and link presence."""

    def __init__(self, target: Target, kind: str, n_tests: int, seed: int, config: GAConfig,
                 n_heldout: int):
        self.target, self.kind, self.n_tests, self.seed = target, kind, int(n_tests), int(seed)
        self.config = config
        self.tests = infer_sequence(target, kind, n_tests, seed)
        self.held = infer_heldout(target, seed, n_heldout) if n_heldout else None
        self._reference = None   # target_reference(target, held), when first needed
        self.lattice = build_lattice(target)
        self.ident = {"target": target.name, "fingerprint": fingerprint(target.model),
                      "tests_kind": kind, "seed": int(seed), "config": config.to_dict()}
        self.observed = target.observe(self.tests)
        self.held_obs = target.observe(self.held) if self.held is not None else None
        self.fresh()

    def fresh(self) -> None:
        rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(3)[0])
        self.ga = PlanarGA.start(self.lattice, self.config, rng)
        self.st = {"done": 0, "best_fitness": [], "evaluations": [], "heldout_error": [],
                   "heldout_mean_error": [], "generations": [], "wall_seconds": 0.0,
                   "marks": []}
        self.best_rest, self.presence = [], []

    def restore(self, meta: dict, arrays: dict, where="the checkpoint") -> None:
        """From `checkpoint` output (checked against this run's tests)."""
        st = meta["study"]
        done = st["done"]
        if done > self.n_tests or not np.array_equal(arrays["study.tests"], self.tests[:done]):
            raise StudyError(f"{where}: the checkpoint has {done} tests, which do not match "
                             f"this run's first tests (--n-tests {self.n_tests})")
        self.st = st
        self.ga = PlanarGA.from_state_dict(self.lattice, meta["ga"], {
            k[3:]: v for k, v in arrays.items() if k.startswith("ga.")})
        self.best_rest = list(arrays["study.best_rest"])
        self.presence = list(arrays["study.presence"])

    @property
    def done(self) -> int:
        return self.st["done"]

    def advance(self, tick=None) -> None:
        """Perform the next test: add it, evolve (refine), measure the held-out
        error and record it (``st``); ``tick(ga)`` after every generation."""
        ga, st, k, lattice = self.ga, self.st, self.done, self.lattice
        t0 = time.perf_counter()
        ga.add_test(self.tests[k], self.observed[k])
        st["marks"].append([ga.evaluations, ga.best()[1]])
        ga.evolve(callback=tick)
        rest, fit = ga.best()
        herr = hmean = sim = None
        if self.held is not None:
            start = np.broadcast_to(ga.evaluation.positions[ga.best_index(), -1],
                                    (1, len(self.held)) + lattice.model.positions.shape)
            hev = evaluate(lattice, rest[None], self.held, self.held_obs, start,
                           **HELDOUT_SOLVE)
            herr = float(total_error(hev.eps)[0])
            hmean = float(hev.eps[0].mean())
            from ..inference.similarity import lattice_similarity, target_reference
            if self._reference is None:   # the target's canonical form: once per run
                self._reference = target_reference(self.target, self.held)
            sim = lattice_similarity(lattice, rest, self.target, self.held,
                                     reference=self._reference)   # docs/canonical.md
        st["done"] = k + 1
        st["best_fitness"].append(fit)
        st["evaluations"].append(ga.evaluations)
        st["heldout_error"].append(herr)
        st.setdefault("heldout_mean_error", []).append(hmean)
        st.setdefault("similarity", [None] * k).append(sim)
        st["generations"].append(ga.generation)
        st["wall_seconds"] += time.perf_counter() - t0
        st["solver_seconds"] = ga.solve_seconds
        st["refinements"] = ga.refinements
        self.best_rest.append(rest)
        self.presence.append(ga.presence())

    def checkpoint(self) -> tuple[dict, dict]:
        """(meta, arrays) of the checkpoint after the tests done so far."""
        gmeta, garrays = self.ga.state_dict()
        arrays = {f"ga.{k2}": v for k2, v in garrays.items()}
        arrays["study.tests"] = self.tests[: self.done]
        arrays["study.best_rest"] = np.array(self.best_rest)
        arrays["study.presence"] = np.array(self.presence)
        return {"study": self.st, "ga": gmeta}, arrays

    def write(self, out: Path, meta=None, arrays=None) -> None:
        """Write the latest test's best model, the summary and the checkpoint."""
        k, st = self.done, self.st
        write_atomic(out / f"best_after_test_{k:02d}.toml",
                     best_model_text(self.lattice, self.target, self.best_rest[-1], n_tests=k,
                                     fitness=st["best_fitness"][-1],
                                     heldout=st["heldout_error"][-1], seed=self.seed))
        _write_summary(out, self.target, self.seed, self.kind, self.tests[:k], st, self.config,
                       done=False)
        if meta is None:
            meta, arrays = self.checkpoint()
        save_study_checkpoint(out / CHECKPOINT, self.ident, meta, arrays)

    def finish(self, out: Path, figures: bool, recording: bool, panel_counts=None) -> dict:
        summary = _write_summary(out, self.target, self.seed, self.kind, self.tests, self.st,
                                 self.config, done=True)
        if figures:
            from ..inference.figures import ga_figures
            ga_figures(out, self.target, self.lattice, self.tests, self.st, self.ga,
                       self.best_rest, self.presence,
                       panel_counts or default_panels(self.n_tests), self.seed)
        if recording:
            write_recording(out / "evolution.rrd", self.target, self.lattice, self.ga,
                            self.tests)
        return summary


def _prepare(target, kind, n_tests, seed, config, n_heldout, force) -> tuple[GAConfig, int]:
    config = config or GAConfig(**target.ga)
    n_heldout = N_HELDOUT if n_heldout is None else n_heldout
    if not force:
        from ..inference.identify import check_identifiable
        check_identifiable(target, infer_sequence(target, kind, n_tests, seed))
    return config, n_heldout


def _resume(r: GARun, out: Path, resume: bool, progress: bool) -> None:
    ckpt = out / CHECKPOINT
    if resume and ckpt.exists():
        meta, arrays = load_study_checkpoint(ckpt, r.ident, what="run")
        r.restore(meta, arrays, where=str(ckpt))
    elif resume and progress:
        print(f"ti-tendon infer: no checkpoint in {out}, starting afresh", file=sys.stderr)


def run(target: Target, kind: str, n_tests: int, *, seed: int = 0, out=None,
        resume: bool = False, config: GAConfig | None = None, progress: bool = True,
        n_heldout: int | None = None, figures: bool = True, recording: bool = True,
        panel_counts=None, on_generation=None, force: bool = False) -> dict:
    """Run (or resume) the study; returns the summary dict (also in summary.json).

    ``on_generation(ga)`` is called after every generation (progress, tests).
    Before any work the data are checked for identifiability
    (`ti_tendon.inference.identify.check_identifiable`); ``force`` skips it."""
    out = Path(out) if out is not None else Path("results") / f"infer-{target.name}"
    config, n_heldout = _prepare(target, kind, n_tests, seed, config, n_heldout, force)
    r = GARun(target, kind, n_tests, seed, config, n_heldout)
    _resume(r, out, resume, progress)
    out.mkdir(parents=True, exist_ok=True)

    from ..progress import progress as progress_bar   # a bar on a terminal, else a line per test

    bar = progress_bar(total=n_tests, initial=r.done, desc=f"infer {target.name}",
                       unit="test", enabled=progress)

    def tick(g):
        if progress and g.generation % 5 == 0:
            bar.set_postfix_str(f"gen {g.generation_in_test} best {g.best()[1]:.4f} "
                                f"stagnant {g.stagnant} evals {g.evaluations}", refresh=True)
        if on_generation is not None:
            on_generation(g)

    try:
        while r.done < n_tests:
            r.advance(tick)
            r.write(out)
            herr = r.st["heldout_error"][-1]
            bar.set_postfix_str(f"best {r.st['best_fitness'][-1]:.4f} held-out err "
                                f"{herr if herr is None else round(herr, 4)} "
                                f"evals {r.ga.evaluations}")
            bar.update(1)
    finally:
        bar.close()
    return r.finish(out, figures, recording, panel_counts)


# ---- several seeds through a pool (local workers or a Dask cluster) -------------------
_RUNS = {}                # per process: GARun by (target text, kind, n_tests, seed, ...)


def one_test_task(spec: dict, state):
    """One test of one seed's run, in a pool worker: ``state`` (meta, arrays) of
    its checkpoint or None.  Returns the new (meta, arrays)."""
    import os

    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    key = (spec["target"]["key"], spec["kind"], spec["n_tests"], spec["seed"],
           json_key(spec["config"]), spec["n_heldout"])
    r = _RUNS.get(key)
    if r is None:
        r = _RUNS[key] = GARun(target_from_payload(spec["target"]), spec["kind"], spec["n_tests"],
                               spec["seed"], GAConfig.from_dict(spec["config"]),
                               spec["n_heldout"])
    if state is None:
        r.fresh()
    else:
        r.restore(*state)
    r.advance()
    return r.checkpoint()


def json_key(obj) -> str:
    import json
    return json.dumps(obj, sort_keys=True)


def run_seeds(target: Target, kind: str, n_tests: int, seeds, *, out=None,
              workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, config: GAConfig | None = None, progress: bool = True,
              n_heldout: int | None = None, figures: bool = True, recording: bool = True,
              force: bool = False) -> dict:
    """Runs of several seeds side by side, one test of one seed per task, on
    ``workers`` local processes or a Dask ``scheduler`` (`ti_tendon.pool`).
    Seed S goes to ``out/seed_S`` with exactly `run`'s files, all written by
    this process (so ``resume`` works the same wherever the tests ran); a
    seed's results equal `run`'s for that seed.  Returns {"seeds": [...],
    "runs": {seed: summary}} (also ``out/seeds.json``)."""
    import os

    from ..pool import drive, open_pool, sigterm_as_interrupt

    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise StudyError("--seeds lists a seed twice")
    out = Path(out) if out is not None else Path("results") / f"infer-{target.name}"
    config, n_heldout = _prepare(target, kind, n_tests, seeds[0], config, n_heldout, force)
    workers = max(1, min(workers or os.cpu_count() or 1, len(seeds)))
    if (workers > 1 or scheduler) and not target.source:
        raise StudyError("a target built in memory cannot be sent to worker processes: "
                         "use workers=1 or a target file")
    payload = target_payload(target)
    remote = open_pool(scheduler=scheduler) if scheduler else None   # connect before any work
    runs, folders = {}, {}
    for s in seeds:
        runs[s] = GARun(target, kind, n_tests, s, config, n_heldout)
        folders[s] = out / f"seed_{s}"
        _resume(runs[s], folders[s], resume, progress)
        folders[s].mkdir(parents=True, exist_ok=True)
    spec = lambda s: {"target": payload, "kind": kind, "n_tests": int(n_tests), "seed": s,
                      "config": config.to_dict(), "n_heldout": n_heldout}
    from ..progress import progress as progress_bar

    bar = progress_bar(total=len(seeds) * n_tests, initial=sum(r.done for r in runs.values()),
                       desc=f"infer {target.name} x{len(seeds)} seeds", unit="test",
                       enabled=progress)

    def task(s):
        r = runs[s]
        if r.done >= n_tests:
            return []
        return [(s, one_test_task, (spec(s), None if r.done == 0 else r.checkpoint()))]

    def on_result(s, result):
        meta, arrays = result
        r = runs[s]
        r.restore(meta, arrays)
        r.write(folders[s], meta, arrays)
        bar.update(1)
        return task(s)

    try:
        with sigterm_as_interrupt():
            drive(remote or open_pool(workers), [t for s in seeds for t in task(s)], on_result)
    finally:
        bar.close()
    summaries = {s: runs[s].finish(folders[s], figures, recording) for s in seeds}
    total = {"target": target.name, "tests_kind": kind, "seeds": seeds,
             "ran_on": f"scheduler {scheduler}" if scheduler else f"{workers} worker(s)",
             "best_fitness": {str(s): summaries[s]["best_fitness"][-1] for s in seeds},
             "heldout_error": {str(s): summaries[s]["heldout_error"][-1] for s in seeds},
             "evaluations": {str(s): summaries[s]["evaluations"][-1] for s in seeds},
             "folders": {str(s): f"seed_{s}" for s in seeds}}
    write_json(out / "seeds.json", total)
    return {"seeds": seeds, "runs": summaries, "total": total}


def default_panels(n_tests: int) -> list[int]:
    """Test counts shown in fig_networks: 1, about a third, and all (paper: 1, 3, 9
    for the A; 1, 10, 30 for Winslow)."""
    return sorted({1, max(1, round(n_tests / 3)), n_tests})


def _write_summary(out, target, seed, kind, tests, st, config, done) -> dict:
    wall = st["wall_seconds"]
    evals = st["evaluations"][-1] if st["evaluations"] else 0
    summary = {
        "target": target.name,
        "seed": int(seed),
        "tests": np.asarray(tests).round(12).tolist(),
        "best_fitness": st["best_fitness"],
        "evaluations": st["evaluations"],
        "heldout_error": st["heldout_error"],
        "heldout_mean_error": st.get("heldout_mean_error", []),
        "similarity": st.get("similarity", []),
        "tests_kind": kind,
        "inputs": list(target.inputs),
        "grounded": list(target.grounded),
        "generations": st["generations"],
        "wall_seconds": wall,
        "solver_seconds": st.get("solver_seconds"),
        "evaluations_per_second": evals / wall if wall > 0 else None,
        "finished": bool(done),
        "config": config.to_dict(),
        "refinements": st.get("refinements", []),   # --refine: one record per test
        "best_models": [f"best_after_test_{k + 1:02d}.toml" for k in range(st["done"])],
        "units": INFER_UNITS,                    # issue 21: the summary describes itself
    }
    write_json(Path(out) / "summary.json", summary)
    return summary


def write_recording(path, target: Target, lattice, ga: PlanarGA, tests) -> None:
    """Rerun recording of the evolution: the best network per generation (under
    the latest test at that time) on the ``generation`` timeline, the best
    fitness as a time series, and the target under the first test."""
    import os
    import types

    import rerun as rr
    import rerun.blueprint as rrb

    from ..recording import log_network, tension_views

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    rec = rr.RecordingStream("ti-tendon infer")
    rec.save(str(tmp))
    rec.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="/", name="best network",
                                           contents="/network/**"),
                         rrb.Spatial3DView(origin="/", name="target", contents="/target/**")),
            rrb.Vertical(rrb.TimeSeriesView(origin="/fitness", name="best fitness"),
                         *tension_views()),    # the best network's tensions, colour legend
            column_shares=[3, 2]),
        collapse_panels=True))
    tres = target.solve(np.asarray(tests)[:1])
    rec.set_time("generation", sequence=0)
    log_network(rec, tres, 0, prefix="target")
    tmax = max((float(s.tension.max(initial=0)) for s in ga.snapshots), default=1.0)
    snaps = {s.generation: s for s in ga.snapshots}
    for g, evals, n_tests, best in ga.history:
        rec.set_time("generation", sequence=int(g))
        rec.set_time("evaluations", sequence=int(evals))
        rec.log("fitness", rr.Scalars(float(best)))
        s = snaps.get(int(g))
        if s is not None and s.n_tests == n_tests:
            view = types.SimpleNamespace(model=lattice.model,
                                         loads=lattice.loads(np.asarray(tests)[s.n_tests - 1]))
            log_network(rec, view, 0, prefix="network", positions=s.positions,
                        tension=s.tension, tension_max=tmax)
    rec.flush()
    rec.disconnect()            # closes the file sink
    del rec
    os.replace(tmp, path)


def main(args) -> int:
    """Entry point of ``ti-tendon infer`` (see the module docstring)."""
    target = load_target(args.target)
    kind = args.tests or target.default_tests
    n = args.n_tests
    if n is None:
        n = len(target.systematic_tests()) if kind == "systematic" and target.systematic \
            else DEFAULT_RANDOM_TESTS
    out = args.out or str(Path("results") / f"infer-{target.name}")
    from ..artifacts import check_output_dir, lock_output_dir
    check_output_dir(out)                      # a file there: one line, exit 2, before any work
    lock_output_dir(out)                       # another run in it: exit 2 (issue 21)
    config = None
    if getattr(args, "refine", None):
        config = GAConfig.from_dict({**GAConfig(**target.ga).to_dict(), "refine": args.refine})
    force = bool(getattr(args, "force", False))
    seeds = getattr(args, "seeds", None)
    if not seeds and (getattr(args, "workers", None) or getattr(args, "scheduler", None)):
        from ..errors import UsageError
        raise UsageError("--workers and --scheduler run several seeds: give --seeds S1 S2 ...")
    if seeds:
        res = run_seeds(target, kind, n, seeds, out=out, workers=getattr(args, "workers", None),
                        scheduler=getattr(args, "scheduler", None), resume=args.resume,
                        config=config, force=force)
        t = res["total"]
        print(f"{target.name}: {len(seeds)} seeds x {n} tests on {t['ran_on']}; held-out "
              f"error per seed " + ", ".join(f"{s}: {v if v is None else round(v, 4)}"
                                            for s, v in t["heldout_error"].items())
              + f"; results in {out}/seed_S", file=sys.stderr)
        return 0
    summary = run(target, kind, n, seed=args.seed, out=out, resume=args.resume, config=config,
                  force=force)
    herr = summary["heldout_error"][-1] if summary["heldout_error"] else None
    print(f"{target.name}: {len(summary['tests'])} tests, best fitness "
          f"{summary['best_fitness'][-1]:.4f}, held-out error "
          f"{'n/a' if herr is None else f'{herr:.4f}'}, {summary['evaluations'][-1]} evaluations "
          f"in {summary['wall_seconds']:.1f} s "
          f"({summary['evaluations_per_second'] or 0:.0f}/s); results in {out}", file=sys.stderr)
    return 0

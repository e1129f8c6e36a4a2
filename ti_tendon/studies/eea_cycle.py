"""One run of one arm of the estimation–exploration study (`ti_tendon.studies.eea`):
a cycle as a task for a worker process or a Dask cluster (`cycle_task`), a run's
files as its driver sees them (`_Chain`: checkpoint and records after every
cycle) and a whole run in this process (`run_one`)."""
from __future__ import annotations

import os
from pathlib import Path

from ..artifacts import write_json
from ..checkpoint import fingerprint, load_study_checkpoint, save_study_checkpoint
from ..inference.eea import EEAConfig, EEARun, make_heldout
from ..inference.lattice import build_lattice
from ..inference.targets import Target, load_target, target_from_payload, target_payload
from ..pool import report


def run_name(arm: str, k: int) -> str:
    return f"{arm}_{k:02d}"


# ---- one cycle (in a worker, on a cluster or in-process) ---------------------------------
_CONTEXT = {}            # per process: (target, lattice, held-out) by target text and seed
_REFERENCE: dict = {}   # the same key → `target_reference` of its held-out tests


def _context(spec: dict, config: EEAConfig):
    key = (spec["target"]["key"], int(spec["seed"]), config.heldout, config.test_space)
    if key not in _CONTEXT:
        target = target_from_payload(spec["target"])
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
    from ..inference.similarity import lattice_similarity, target_reference  # docs/canonical.md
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

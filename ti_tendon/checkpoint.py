"""Checkpoints of long runs: one format, one identity check, RNG state.

A checkpoint is one ``.npz`` file: numpy arrays plus a JSON header
(``__meta__``), written atomically and read with ``allow_pickle=False`` (a
checkpoint is data, never executed).  The header of a study checkpoint holds

* ``version`` — `VERSION`, bumped whenever the layout changes (a checkpoint of
  another version is refused rather than misread);
* ``ident`` — what the run *is* (target and its fingerprint, seed, settings,
  ...): resuming with a different identity is refused with one line
  (`StudyError`, exit status 2 from the CLI);
* whatever the run needs to continue (counters, RNG bit-generator states from
  `rng_state`, records).

Used by ``ti-tendon infer`` (`ti_tendon.studies.planar_ga`) and ``ti-tendon
explore`` (`ti_tendon.studies.eea`).
"""
from __future__ import annotations

import hashlib
import io as _io
import json
from pathlib import Path

import numpy as np

from .errors import StudyError

VERSION = 2          # 2: one Population layout for both searches (issue 12)


def save_checkpoint(path, meta: dict, arrays: dict) -> None:
    """Atomically write (meta, arrays) to one ``.npz`` file (no pickles: the meta
    goes in as a JSON string)."""
    from .artifacts import write_atomic

    buf = _io.BytesIO()
    np.savez(buf, __meta__=np.array(json.dumps(meta)), **arrays)
    write_atomic(path, buf.getvalue())


def load_checkpoint(path) -> tuple[dict, dict]:
    """Read a `save_checkpoint` file (``allow_pickle=False``)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "__meta__"}
        meta = json.loads(str(z["__meta__"]))
    return meta, arrays


def save_study_checkpoint(path, ident: dict, meta: dict, arrays: dict) -> None:
    """A study checkpoint: `VERSION`, ``ident`` and the run's own meta."""
    save_checkpoint(path, {"version": VERSION, "ident": ident, **meta}, arrays)


def load_study_checkpoint(path, ident: dict, what: str = "run") -> tuple[dict, dict]:
    """Read a study checkpoint and check that it is this ``ident``'s, else
    `StudyError` (one line: unreadable, other version, or another run)."""
    path = Path(path)
    try:
        meta, arrays = load_checkpoint(path)
    except Exception as exc:    # noqa: BLE001 — a damaged file is a user-facing problem
        raise StudyError(f"{path}: cannot read the checkpoint ({exc})") from None
    if meta.get("version") != VERSION:
        raise StudyError(f"{path}: the checkpoint is of format version {meta.get('version')} "
                         f"(this ti-tendon writes {VERSION}); use another --out or drop "
                         "--resume")
    if json_normal(meta.get("ident")) != json_normal(ident):
        raise StudyError(f"{path}: the checkpoint is for another {what} (target, test kind, "
                         "seed or settings differ); use another --out or drop --resume")
    return meta, arrays


def json_normal(obj):
    """``obj`` as it comes back from JSON (tuples → lists, ...)."""
    return json.loads(json.dumps(obj))


def rng_state(rng: np.random.Generator) -> dict:
    """The Generator's bit-generator state (JSON-able)."""
    return rng.bit_generator.state


def rng_from_state(state: dict) -> np.random.Generator:
    """A Generator continuing exactly from `rng_state` output."""
    rng = np.random.Generator(getattr(np.random, state["bit_generator"])())
    rng.bit_generator.state = state
    return rng


def fingerprint(model) -> str:
    """A short hash of a model's file form (part of a run's identity)."""
    from .model_file import model_to_toml

    return hashlib.sha256(model_to_toml(model).encode()).hexdigest()[:16]

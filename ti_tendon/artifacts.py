"""What the commands and studies write: atomic files, JSON, figures, and the
up-front check of every output path.

* `write_atomic` — readers see the old content or the new, never half a file
  (a temporary file in the same folder, fsync, then `os.replace`).
* `write_json` — atomic JSON of plain data and NumPy scalars/arrays: non-finite
  floats become ``null``, ``-0.0`` becomes ``0.0``, and floats are rounded to
  ``significant`` digits (default 12: the f64 solver's results carry no more
  than that — a residual of ``9.999999999999999e-06`` is written ``1e-05``).
  Pass ``significant=7`` for f32 results, ``None`` to keep every digit.
* `write_csv` — a header and rows as an atomic CSV file.
* `save_figure` — a matplotlib figure as an atomic PNG; `pyplot` — matplotlib
  on its headless backend, for the modules that draw them.
* `check_output_file` / `check_output_dir` — called by the CLI and the studies
  *before* any work, so a bad ``--json``/``--out``/``--rerun`` is one line and
  exit 2 (`UsageError`) instead of a traceback after minutes of computing.

This module imports nothing from the package but `errors`, so every layer can
use it without import cycles.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

from .errors import UsageError

JSON_SIGNIFICANT_F64 = 12   # digits a converged f64 solve determines (residual ≈ 1e-6 × load)
JSON_SIGNIFICANT_F32 = 7


# --- output paths, checked before any work ---------------------------------------
def check_output_file(path, what: str = "output") -> Path:
    """Refuse (`UsageError`) an output *file* path that cannot be written:
    an existing folder, or a path whose folder does not exist (or is a file).
    Returns the path.  Nothing is created."""
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise UsageError(f"{what} {str(path)!r}: give a file name")
    if p.is_dir():
        raise UsageError(f"{path}: is a folder, give a file name for the {what}")
    parent = p.resolve().parent
    if not parent.exists():
        raise UsageError(f"{path}: folder {_shown(p.parent)} does not exist")
    if not parent.is_dir():
        raise UsageError(f"{path}: {_shown(p.parent)} is a file, not a folder")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{path}: folder {_shown(p.parent)} is not writable")
    return p


def check_output_dir(path, what: str = "output folder") -> Path:
    """Refuse (`UsageError`) an output *folder* that cannot be made or written:
    an existing file, or a path under an existing file.  A folder that does
    not exist yet is fine (it is made when the first result is written).
    Returns the path.  Nothing is created."""
    p = Path(path)
    if str(path) == "":
        raise UsageError(f"{what}: give a folder name")
    if p.exists() and not p.is_dir():
        raise UsageError(f"{path}: is a file, not a folder (the {what})")
    # the nearest existing ancestor must be a writable folder
    q = p.resolve()
    while not q.exists():
        q = q.parent
    if not q.is_dir():
        raise UsageError(f"{path}: {q} is a file, not a folder")
    if not os.access(q, os.W_OK):
        raise UsageError(f"{path}: folder {q} is not writable")
    return p


def _shown(p: Path) -> str:
    return str(p) if str(p) not in ("", ".") else "."


# --- atomic writes -------------------------------------------------------------------
def write_atomic(path, data: str | bytes) -> None:
    """Write a file so that readers see the old or the new content, never half.
    The folder is made if needed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def json_ready(obj, significant: int | None = JSON_SIGNIFICANT_F64):
    """Plain JSON data for ``obj``: NumPy scalars and arrays become Python
    numbers and lists, non-finite floats ``None``, ``-0.0`` ``0.0``, floats
    rounded to ``significant`` digits (``None``: exact)."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        if not math.isfinite(obj):
            return None
        if significant is not None and obj != 0.0:
            obj = float(f"{obj:.{significant}g}")
        return obj + 0.0               # -0.0 + 0.0 == +0.0
    if isinstance(obj, dict):
        return {k: json_ready(v, significant) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v, significant) for v in obj]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):      # NumPy scalar or array
        return json_ready(obj.tolist(), significant)
    return obj


def write_json(path, obj, significant: int | None = JSON_SIGNIFICANT_F64) -> None:
    """Atomically write ``obj`` as JSON (see the module docstring for the rounding)."""
    write_atomic(path, json.dumps(json_ready(obj, significant), indent=1) + "\n")


def write_csv(path, header, rows) -> None:
    """Atomically write ``header`` and ``rows`` (sequences of cells) as CSV."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    write_atomic(path, buf.getvalue())


def pyplot():
    """``matplotlib.pyplot`` on the headless Agg backend (figures go to files)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path, dpi: int = 130) -> None:
    """Save a matplotlib figure as a PNG, atomically."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    write_atomic(path, buf.getvalue())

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
* `lock_output_dir` — a study's hold on its ``--out`` folder (issue 21): a
  ``.ti-tendon.lock`` file there names the pid, host and command of the run;
  a second run into the folder while that one lives is refused (`UsageError`:
  one line naming the pid, exit 2), the lock of a process that is gone is
  taken over with one line on stderr, and the lock is removed when the run
  ends (`release_output_locks`, called by the CLI's ``main`` in ``finally``,
  so also on Ctrl-C and exceptions; an ``atexit`` hook besides).

This module imports nothing from the package but `errors`, so every layer can
use it without import cycles.
"""
from __future__ import annotations

import atexit
import json
import math
import os
import socket
import sys
import tempfile
import time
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


# --- a lock on an output folder ----------------------------------------------------
LOCK_NAME = ".ti-tendon.lock"
_HELD: dict = {}              # resolved folder -> (fd, lock path, folders made, owner pid)

try:                          # held while the run lives: closes the take-over race
    import fcntl as _fcntl
except ImportError:           # pragma: no cover  (Windows: the pid check alone)
    _fcntl = None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # someone else's process: alive
        return True
    except (OverflowError, ValueError, OSError):
        return False
    return True


def _read_lock(fd) -> dict | None:
    os.lseek(fd, 0, os.SEEK_SET)
    raw = b""
    while chunk := os.read(fd, 65536):
        raw += chunk
    if not raw.strip():
        return None
    try:
        info = json.loads(raw)
        int(info["pid"])
        return info
    except (ValueError, KeyError, TypeError):
        return {"pid": None, "unreadable": raw[:200].decode(errors="replace")}


def _held_message(folder, info) -> str:
    where = "" if info.get("host") in (None, socket.gethostname()) else f" on {info['host']}"
    since = f" since {info['started']}" if info.get("started") else ""
    cmd = f" ({info['command']})" if info.get("command") else ""
    return (f"{folder}: in use by a running ti-tendon, pid {info['pid']}{where}{since}{cmd}; "
            f"wait for it to finish or give another --out (its lock: "
            f"{Path(folder) / LOCK_NAME})")


def lock_output_dir(folder, command: str | None = None) -> Path:
    """Take the lock on output folder ``folder`` for this process (see the
    module docstring); the folder is made if needed (and removed again at
    release if the run left it empty).  Raises `UsageError` if a live process
    holds it.  Taking it again in the same process is a no-op.  Returns the
    lock file's path."""
    folder = Path(folder)
    key = str(folder.resolve())
    if key in _HELD:
        return _HELD[key][1]
    made = []
    q = folder.resolve()
    while not q.exists():
        made.append(q)
        q = q.parent
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    if command is None:
        command = " ".join(["ti-tendon", *sys.argv[1:]])
    try:
        for _ in range(20):
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                if _fcntl is not None:
                    try:
                        _fcntl.flock(fd, _fcntl.LOCK_EX | _fcntl.LOCK_NB)
                    except BlockingIOError:       # a live run holds it right now
                        info = _read_lock(fd) or {"pid": "unknown"}
                        raise UsageError(_held_message(folder, info)) from None
                    try:                          # the file we locked is still the lock?
                        same = os.fstat(fd).st_ino == os.stat(path).st_ino
                    except FileNotFoundError:
                        same = False
                    if not same:                  # released under us: try again
                        os.close(fd)
                        continue
                info = _read_lock(fd)
                if info is not None and info.get("pid") != os.getpid():
                    pid, host = info.get("pid"), info.get("host")
                    if pid is not None and host not in (None, socket.gethostname()):
                        raise UsageError(_held_message(folder, info)
                                         + " — a lock from another host; delete it if that "
                                           "run is gone")
                    if pid is not None and _pid_alive(int(pid)):
                        raise UsageError(_held_message(folder, info))
                    what = (f"pid {pid}, no longer running" if pid is not None
                            else "unreadable")
                    print(f"ti-tendon: {folder}: taking over a stale lock ({what}"
                          f"{'; ' + info['command'] if info.get('command') else ''})",
                          file=sys.stderr)
                mine = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
                os.ftruncate(fd, 0)
                os.lseek(fd, 0, os.SEEK_SET)
                os.write(fd, (json.dumps(mine) + "\n").encode())
                os.fsync(fd)
                _HELD[key] = (fd, path, made, os.getpid())
                return path
            except BaseException:
                os.close(fd)
                raise
        raise UsageError(f"{folder}: could not take the lock {path} (it keeps changing)")
    except BaseException:
        _remove_empty(made)
        raise


def _remove_empty(made) -> None:
    for d in made:            # innermost first
        try:
            d.rmdir()
        except OSError:
            break


def release_output_locks() -> None:
    """Remove every lock this process holds (`lock_output_dir`), and the
    folders it made for them if the run left them empty."""
    for key in list(_HELD):
        fd, path, made, owner = _HELD.pop(key)
        if owner != os.getpid():          # a forked child: the lock is its parent's
            continue
        try:
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                os.unlink(path)
        except OSError:
            pass
        finally:
            os.close(fd)
        _remove_empty(made)


atexit.register(release_output_locks)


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


FORCE_KEYS = ("reaction", "tension", "tension_min", "tension_max", "contact_force")
NEGLIGIBLE = 1e-12          # of the case's largest force: written as 0 (issue 21)


def largest_magnitude(obj, keys=FORCE_KEYS) -> float:
    """The largest |number| found under any of ``keys`` in nested dicts/lists."""
    best = 0.0

    def walk(x, inside):
        nonlocal best
        if isinstance(x, dict):
            for k, v in x.items():
                walk(v, inside or k in keys)
        elif isinstance(x, (list, tuple)):
            for v in x:
                walk(v, inside)
        elif inside and isinstance(x, (int, float)) and not isinstance(x, bool) \
                and math.isfinite(x):
            best = max(best, abs(float(x)))
    walk(obj, False)
    return best


def zero_negligible(obj, scale: float, keys=FORCE_KEYS, rel: float = NEGLIGIBLE):
    """A copy of ``obj`` in which every number under one of ``keys`` whose
    magnitude is below ``rel × scale`` is ``0.0`` — round-off such as a
    reaction of 1.1e-37 N where the answer is zero (``solve --json`` passes the
    case's largest force as ``scale``).  Other numbers are kept as they are."""
    limit = rel * float(scale)

    def walk(x, inside):
        if isinstance(x, dict):
            return {k: walk(v, inside or k in keys) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [walk(v, inside) for v in x]
        if inside and isinstance(x, float) and math.isfinite(x) and abs(x) < limit:
            return 0.0
        return x
    return walk(obj, False)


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

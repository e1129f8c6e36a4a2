"""Taichi start-up: one place that chooses the backend and the float precision.

``ti.init`` is global to the process; `ensure` (re)initialises only when the
requested ``(arch, precision)`` changes.  ``arch="gpu"`` in Taichi silently
falls back to the CPU; here an arch that is not really available is an error.
``TI_TENDON_CPU_THREADS=N`` (environment) caps the CPU threads Taichi uses
(the estimation–exploration workers set 1: the processes fill the cores).
"""
from __future__ import annotations

import os

from .errors import BackendError

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")  # ti.init otherwise phones home
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # keep stdout for results

ARCHES = ("cpu", "cuda", "vulkan", "metal", "gpu")
PRECISIONS = ("f64", "f32")
_current: tuple[str, str] | None = None




def ensure(arch: str = "cpu", precision: str = "f64") -> None:
    """Initialise Taichi for ``arch`` ('cpu', 'cuda', 'vulkan', 'metal', 'gpu') and
    ``precision`` ('f64' or 'f32'), unless it already is."""
    global _current
    if arch not in ARCHES:
        raise BackendError(f"unknown arch {arch!r}; choose one of {', '.join(ARCHES)}")
    if precision not in PRECISIONS:
        raise BackendError(f"unknown precision {precision!r}; choose f64 or f32")
    if _current == (arch, precision):
        return
    import taichi as ti

    want = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "metal": ti.metal,
            "gpu": ti.gpu}[arch]
    import contextlib
    import sys

    with contextlib.redirect_stdout(sys.stderr):  # ti.init prints "Starting on arch=…"
        extra = {}
        threads = os.environ.get("TI_TENDON_CPU_THREADS", "")
        if threads.isdigit() and int(threads) > 0:  # e.g. 1 in each worker of a pool
            extra["cpu_max_num_threads"] = int(threads)
        ti.init(arch=want, default_fp=ti.f64 if precision == "f64" else ti.f32,
                log_level=ti.WARN, offline_cache=True, **extra)
    got = ti.lang.impl.current_cfg().arch
    if arch != "cpu" and got in (ti.x64, ti.arm64):
        _current = None
        raise BackendError(f"arch {arch!r} is not available on this machine "
                           "(Taichi fell back to the CPU)")
    _current = (arch, precision)


def on_cpu() -> bool:
    """Whether Taichi runs on the CPU (or is not initialised yet)."""
    return _current is None or _current[0] == "cpu"


def float_dtype():
    import numpy as np
    return np.float64 if _current is None or _current[1] == "f64" else np.float32

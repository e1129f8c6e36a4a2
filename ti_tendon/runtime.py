"""Taichi start-up: one place that chooses the backend and the float precision.

``ti.init`` is global to the process; `ensure` (re)initialises only when the
requested ``(arch, precision)`` changes.  ``arch="gpu"`` in Taichi silently
falls back to the CPU — or, on a machine without any GPU driver, crashes the
process (segfault inside ``ti.init``, measured with Taichi 1.7.4).  So a
non-CPU arch is first tried in a child process (`probe`, once per process and
arch): an arch that is not really available is a `BackendError` (exit 2 from
the CLI), never a crash or a silent CPU run.

Quiet by default: Taichi's ``[Taichi] Starting on arch=…`` line is swallowed
unless `set_verbose` (the CLI's ``--verbose``) or ``TI_TENDON_VERBOSE=1`` is set
(the environment variable reaches worker processes too).
``TI_TENDON_CPU_THREADS=N`` (environment) caps the CPU threads Taichi uses
(the estimation–exploration workers set 1: the processes fill the cores).
"""
from __future__ import annotations

import functools
import linecache
import os
import sys
import textwrap

from .errors import BackendError

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")  # ti.init otherwise phones home
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # keep stdout for results

ARCHES = ("cpu", "cuda", "vulkan", "metal", "gpu")
PRECISIONS = ("f64", "f32")
CPU_ARCH_NAMES = ("x64", "arm64")     # what Taichi calls the CPU backends
PROBE_TIMEOUT_S = 180.0               # a CUDA context and a first compile take seconds
_current: tuple[str, str] | None = None
_probed: dict[str, str] = {}          # arch asked for -> Taichi arch it started on


def set_verbose(on: bool = True) -> None:
    """Show (or hide) Taichi's start-up banner, here and in child processes."""
    os.environ["TI_TENDON_VERBOSE"] = "1" if on else "0"


def verbose() -> bool:
    return os.environ.get("TI_TENDON_VERBOSE", "0") not in ("", "0", "false", "False")


_PROBE_CODE = """
import os, sys
os.environ["TI_SKIP_VERSION_CHECK"] = "ON"
os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "False"
import taichi as ti
ti.init(arch=getattr(ti, sys.argv[1]), log_level=ti.ERROR, offline_cache=False)
print("TI_TENDON_PROBE", ti.lang.impl.current_cfg().arch, flush=True)
"""


def import_taichi():
    """``import taichi``, without the DeprecationWarning Taichi 1.7.4's own start-up
    raises on Python ≥ 3.11 (``locale.getdefaultlocale`` in taichi/_lib/utils.py):
    it is not ours to fix and would show in every test run and ``-W`` session."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*getdefaultlocale", category=DeprecationWarning)
        import taichi
    return taichi


def probe(arch: str) -> str:
    """The Taichi backend that ``arch`` really starts on here ('cuda', 'vulkan',
    'x64', …), found by a ``ti.init`` in a child process (a missing driver may
    crash it; this process survives).  Cached per process.  Raises
    `BackendError` when the child crashes or cannot start."""
    if arch in _probed:
        return _probed[arch]
    import subprocess

    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE_CODE, arch], capture_output=True,
                              text=True, timeout=PROBE_TIMEOUT_S,
                              env=dict(os.environ, TI_LOG_LEVEL="error"))
    except subprocess.TimeoutExpired:
        raise BackendError(f"arch {arch!r}: Taichi did not start within "
                           f"{PROBE_TIMEOUT_S:.0f} s; use --arch cpu") from None
    got = None
    for line in proc.stdout.splitlines():
        if line.startswith("TI_TENDON_PROBE "):
            got = line.split()[-1].rsplit(".", 1)[-1]
    if proc.returncode != 0 or got is None:
        how = (f"the process crashed (signal {-proc.returncode})" if proc.returncode < 0
               else f"the process failed (exit status {proc.returncode})")
        raise BackendError(f"arch {arch!r} is not available on this machine: starting Taichi "
                           f"on it, {how}; use --arch cpu")
    _probed[arch] = got
    return got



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
    if arch != "cpu" and probe(arch) in CPU_ARCH_NAMES:
        raise BackendError(f"arch {arch!r} is not available on this machine "
                           "(Taichi would fall back to the CPU); use --arch cpu")
    ti = import_taichi()
    _quick_front_end()

    want = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "metal": ti.metal,
            "gpu": ti.gpu}[arch]
    import contextlib
    import io

    # ti.init prints "[Taichi] Starting on arch=…" on stdout: to stderr when verbose, else nowhere
    with contextlib.redirect_stdout(sys.stderr if verbose() else io.StringIO()):
        extra = {}
        threads = os.environ.get("TI_TENDON_CPU_THREADS", "")
        if threads.isdigit() and int(threads) > 0:  # e.g. 1 in each worker of a pool
            extra["cpu_max_num_threads"] = int(threads)
        if "TI_LOG_LEVEL" not in os.environ:   # a user's own level wins (Taichi warns otherwise)
            extra["log_level"] = ti.WARN
        if "TI_CFG_OPTIMIZATION" not in os.environ:   # (a user's own setting wins)
            # Taichi's own CFG passes (store-to-load forwarding, dead-store
            # elimination) were 99 % of compiling the relaxation kernel: their
            # reaching-definition analysis grows faster than the kernel, whose
            # whole body is one task (one thread per network).  Without them
            # the exact-string kernel compiles in 22 s instead of 138 s and the
            # chain kernel in ~2 s instead of ~12 s; LLVM's optimiser does the
            # same work later, and the kernels run as fast (finger batch, 96
            # networks × 150 sweeps: 27.6 vs 30.3 µs per network-sweep chain,
            # 4,984 vs 5,165 µs exact).  Results agree to rounding (the
            # sensitivity study's tensions within 3.5e-3 N, its tolerance).
            # (Measured when the kernel was younger: later the fused exact
            # kernel took ~43 s cold on a small model, most of it whole-kernel
            # CSE, and was split into stages: see kernels/relax.py.)
            extra["cfg_optimization"] = False
        ti.init(arch=want, default_fp=ti.f64 if precision == "f64" else ti.f32,
                offline_cache=True, **extra)
    got = ti.lang.impl.current_cfg().arch
    if arch != "cpu" and got in (ti.x64, ti.arm64):
        _current = None
        raise BackendError(f"arch {arch!r} is not available on this machine "
                           "(Taichi fell back to the CPU)")
    _current = (arch, precision)


def _quick_front_end() -> None:
    """Two savings in Taichi 1.7.4's front end, which turns every kernel's Python
    into its IR in every process (the kernel cache warm or not), each
    ``ti.func`` once per call site (measured by cProfile on `study sensitivity`,
    this 2-core machine: 10.3 s for the exact strings' three kernels):

    - each statement is labelled with its file, line and code only, not the
      caret-marked excerpt Taichi formats for every AST node
      (``ASTTransformerContext.get_pos_info``; its text wrapping was 4.9 s).
      A compile error in a kernel still names the file, line and code;
    - a function's source is read once, not at each of its call sites
      (``inspect`` tokenising the module's lines again: ~2 s), and its lines
      are tab-expanded and dedented once (``textwrap``, per line at every call
      site: 0.5 s of cProfile's 1.0 s in ``_get_tree_and_ctx``).
    """
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils as utils

    context = getattr(utils, "ASTTransformerContext", None)
    if context is None or getattr(context, "_ti_tendon_quick", False) \
            or not hasattr(context, "get_pos_info"):
        return

    def get_pos_info(self, node):
        return (f'File "{self.file}", line {node.lineno + self.lineno_offset}, '
                f"in {self.func.func.__name__}:\n{self.src[node.lineno - 1]}\n")

    context.get_pos_info = get_pos_info
    context._ti_tendon_quick = True
    for name in ("getsourcelines", "getsourcefile"):
        read = getattr(kernel_impl, name, None)
        if read is not None:
            setattr(kernel_impl, name, functools.lru_cache(maxsize=None)(read))
    if getattr(kernel_impl, "textwrap", None) is textwrap:
        kernel_impl.textwrap = _RememberedTextwrap()


class _RememberedTextwrap:
    """``textwrap`` for Taichi's front end, its ``fill`` and ``dedent`` remembered
    (pure functions of their arguments: the same lines at every call site)."""

    fill = staticmethod(functools.lru_cache(maxsize=None)(textwrap.fill))
    dedent = staticmethod(functools.lru_cache(maxsize=None)(textwrap.dedent))

    def __getattr__(self, name):
        return getattr(textwrap, name)


def quick_decorators() -> None:
    """Taichi 1.7.4's ``ti.func`` and ``ti.kernel`` decorators ask whether they
    stand in a class body by ``inspect.getframeinfo`` of the caller's frame,
    which finds the module of every frame's file anew (``inspect.getmodule``
    over ``sys.modules``): 0.55 s (cProfile) of importing this package's
    kernels, in every process.  The same question by the frame's line alone
    (``linecache``).  Call before the kernels' modules are imported
    (`ti_tendon.kernels` does)."""
    import_taichi()
    from taichi.lang import kernel_impl

    original = getattr(kernel_impl, "_inside_class", None)
    patterns = getattr(kernel_impl, "_KERNEL_CLASS_STACKFRAME_STMT_RES", None)
    if original is None or patterns is None or getattr(original, "_ti_tendon_quick", False):
        return

    def inside_class(level_of_class_stackframe):
        try:
            frame = sys._getframe(level_of_class_stackframe)
        except ValueError:
            return False
        line = linecache.getline(frame.f_code.co_filename, frame.f_lineno).strip()
        return any(pattern.match(line) for pattern in patterns)

    inside_class._ti_tendon_quick = True
    kernel_impl._inside_class = inside_class


def started() -> None:
    """Start Taichi on the CPU in f64 unless it is already started (a solver
    object used without `ti_tendon.solve`, which starts it itself)."""
    if _current is None:
        ensure()


def on_cpu() -> bool:
    """Whether Taichi runs on the CPU (or is not initialised yet)."""
    return _current is None or _current[0] == "cpu"


def float_dtype():
    import numpy as np
    return np.float64 if _current is None or _current[1] == "f64" else np.float32

"""A kernel launched many times on the same arrays, its arguments bound once.

Taichi 1.7's Python launch walks every argument on each call: on this 2-core
machine ~19 µs per array, ~1 ms for the relaxation's four argument packs (51
arrays).  Exact strings launch three kernels per sweep (kernels/relax.py), so
for a few networks the launches cost several times the sweep itself.
`BoundKernel` makes its first launch through Taichi's own path, keeps the
launch context that call filled (the arrays' pointers, the argument packs),
and later launches re-set only the scalar arguments named as changing, then
hand the same context to the program again.

Only on the CPU backend: there an array argument is the NumPy array's own
memory, read and written in place; on a GPU Taichi copies a NumPy argument to
the device and back within each launch and rewrites the context's pointers as
it does, so a context cannot be launched twice: there `bind` is Taichi's plain
launch, and the solver mirrors its arrays on the device once per solve
(`DeviceArrays`; tried on the CPU, it gives the same bits — no GPU here to
time it on).  Written against ``taichi==1.7.4`` (pinned in pyproject.toml);
`tests/test_engine.py` checks a bound run against plain launches bit for bit.

A launcher can also name Taichi compile settings for its kernel
(`compile_settings`): they hold while a launch may compile it — the first one
of a `BoundKernel`, every one of a `plain_launch` (Taichi keys its compiled
kernels, in memory and in the offline cache, by the whole compile config, so
a later launch under other settings would compile the kernel again).
"""
from __future__ import annotations

import contextlib

from .. import runtime

# Taichi's own IR optimisation at level 0 (``CompileConfig.opt_level``): no
# whole-kernel CSE, the pass that grows fastest with a kernel's size; LLVM's
# optimiser still runs.  For kernels that cost little per launch against
# their compile (see `Relaxation._staged` for the measurements).
QUICK_COMPILE = {"opt_level": 0}


@contextlib.contextmanager
def compile_settings(settings: dict | None):
    """Taichi's compile config with ``settings`` (field: value) while inside."""
    if not settings:
        yield
        return
    from taichi.lang import impl

    cfg = impl.current_cfg()
    before = {name: getattr(cfg, name) for name in settings}
    for name, value in settings.items():
        setattr(cfg, name, value)
    try:
        yield
    finally:
        for name, value in before.items():
            setattr(cfg, name, value)


class _Recorder:
    """The Taichi program, passed through, keeping the last (kernel data, launch
    context) it launched."""

    def __init__(self, prog):
        self.prog = prog
        self.launched = None

    def __getattr__(self, name):
        return getattr(self.prog, name)

    def launch_kernel(self, data, ctx):
        self.launched = (data, ctx)
        return self.prog.launch_kernel(data, ctx)


def _arguments(kernel, args: tuple, values: dict) -> list:
    """``args`` with the arguments named in ``values`` replaced."""
    full = list(args)
    names = [a.name for a in kernel._primal.arguments]
    for name, v in values.items():
        full[names.index(name)] = v
    return full


class BoundKernel:
    """Launches of ``kernel`` on ``args``, the scalars in ``changing`` (their names)
    given by keyword at each call: the first through Taichi, the later ones
    re-launching its launch context with only those re-set.  The arrays must
    stay alive and C-contiguous (they are held here)."""

    def __init__(self, kernel, args: tuple, changing: tuple[str, ...],
                 settings: dict | None = None):
        import numpy as np
        from taichi.types import primitive_types
        from taichi.types.annotations import template

        for a in args:
            for v in getattr(a, "_ArgPack__entries", {}).values():
                if isinstance(v, np.ndarray) and not v.flags.c_contiguous:
                    raise ValueError("bound kernels need C-contiguous arrays")
        primal = kernel._primal
        slot = 0
        self._slots = {}
        for arg in primal.arguments:
            if isinstance(arg.annotation, template):
                continue
            if arg.name in changing:
                self._slots[arg.name] = (slot,
                                         id(arg.annotation) in primitive_types.integer_type_ids)
            slot += 1
        missing = set(changing) - set(self._slots)
        if missing:
            raise ValueError(f"no scalar argument {sorted(missing)} in {primal.func.__name__}")
        self._kernel = kernel
        self._args = args   # keeps the packs and their arrays alive
        self._settings = settings
        self._ctx = None

    def __call__(self, **values):
        if self._ctx is None:   # the first launch: Taichi's, recorded
            from taichi.lang import impl

            rt = impl.get_runtime()
            recorder = _Recorder(rt.prog)
            rt.prog = recorder
            try:
                with compile_settings(self._settings):
                    self._kernel(*_arguments(self._kernel, self._args, values))
            finally:
                rt.prog = recorder.prog
            self._data, self._ctx = recorder.launched
            self._prog = rt.prog
            return
        for name, v in values.items():
            slot, is_int = self._slots[name]
            if is_int:
                self._ctx.set_arg_int((slot,), int(v))
            else:
                self._ctx.set_arg_float((slot,), float(v))
        self._prog.launch_kernel(self._data, self._ctx)


def plain_launch(kernel, args: tuple, changing: tuple[str, ...], settings: dict | None = None):
    """`bind`'s call signature over Taichi's own launch (every argument set at
    every call)."""
    def launch(**values):
        with compile_settings(settings):
            kernel(*_arguments(kernel, args, values))

    return launch


def bind(kernel, args: tuple, changing: tuple[str, ...], settings: dict | None = None):
    """A launcher of ``kernel`` on ``args`` whose scalars ``changing`` are given by
    keyword at each call, compiled under ``settings`` (`compile_settings`; None:
    Taichi's config as it is).  On the CPU a `BoundKernel`; elsewhere
    `plain_launch`."""
    if runtime.on_cpu():
        return BoundKernel(kernel, args, changing, settings)
    return plain_launch(kernel, args, changing, settings)


class DeviceArrays:
    """Dicts of NumPy arrays mirrored in Taichi ndarrays, for launching kernels
    many times on a GPU without Taichi copying every NumPy argument to the
    device and back within each launch.  ``device[i]`` mirrors ``host[i]``;
    `pull` copies the named dicts back."""

    def __init__(self, *host: dict):
        import taichi as ti
        from taichi.lang.util import to_taichi_type

        self.host = host
        self.device = []
        for d in host:
            mirrored = {}
            for name, a in d.items():
                nd = ti.ndarray(to_taichi_type(a.dtype), a.shape)
                nd.from_numpy(a)
                mirrored[name] = nd
            self.device.append(mirrored)

    def pull(self, *which: int):
        """Copy the device's arrays of dicts ``which`` into the host's, in place."""
        for i in which:
            for name, nd in self.device[i].items():
                self.host[i][name][...] = nd.to_numpy()

    def done(self, i: int, name: str) -> bool:
        """Whether every entry of the device's array ``name`` of dict i is nonzero."""
        return bool(self.device[i][name].to_numpy().all())

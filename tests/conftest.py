"""Shared fixtures of the relaxation-engine tests.

Taichi is initialised once per process and per precision (a switch from f64 to
f32 re-initialises it and recompiles the kernel), so every test marked ``f32``
is moved to the end of the session: one f64 compile, then one f32 compile.
"""
from __future__ import annotations

import os

os.environ["TI_SKIP_VERSION_CHECK"] = "ON"   # before taichi is imported anywhere
os.environ.setdefault("TI_LOG_LEVEL", "warn")

from pathlib import Path

import numpy as np
from scipy.optimize import brentq
import pytest

import ti_tendon
from ti_tendon import ModelBuilder

MODELS = Path(ti_tendon.__file__).resolve().parent / "data" / "models"
EA_STD = 1000.0 * np.pi * 0.5 ** 2          # E·A of a 1 GPa, r = 0.5 mm tendon, N


def pytest_configure(config):
    config.addinivalue_line("markers", "f32: runs Taichi in single precision (grouped last)")


def pytest_collection_modifyitems(config, items):
    f64 = [it for it in items if it.get_closest_marker("f32") is None]
    f32 = [it for it in items if it.get_closest_marker("f32") is not None]
    items[:] = f64 + f32


@pytest.fixture(scope="session")
def models_dir() -> Path:
    return MODELS


def v_pair_builder(rest_length=None, load=(0.0, -10.0, 0.0), name="V") -> ModelBuilder:
    """The bundled two-string V in code: anchors at (±40, 0), hub at (0, -30)."""
    b = ModelBuilder(name)
    b.add_node("left", [-40.0, 0.0, 0.0], fixed=True)
    b.add_node("right", [40.0, 0.0, 0.0], fixed=True)
    b.add_node("hub", [0.0, -30.0, 0.0])
    b.add_string("l", "left", "hub", modulus=1000.0, radius=0.5, rest_length=rest_length)
    b.add_string("r", "right", "hub", modulus=1000.0, radius=0.5, rest_length=rest_length)
    b.add_load("hub", load)
    return b


def random_network(seed: int, dim: int = 3, n_free: int = 6, n_anchor: int | None = None,
                   n_links: int = 6, load_scale: float = 3.0):
    """A pre-tensioned random string network (seeded numpy Generator).

    Fixed anchors sit on a circle (dim 2, z = 0) or a sphere (dim 3) of radius
    60 mm; free nodes inside; each free node is tied to its 3 (2-D) or 4 (3-D)
    nearest anchors and ``n_links`` random free–free links are added.  Every
    string is 2–6 % shorter than its initial length (pre-tension), moduli and
    radii vary, and each free node carries a random load (in-plane when 2-D).
    """
    rng = np.random.default_rng(seed)
    n_anchor = n_anchor or (8 if dim == 2 else 6)
    b = ModelBuilder(f"random {dim}-D #{seed}")
    anchors, free = [], []
    for i in range(n_anchor):
        if dim == 2:
            th = 2 * np.pi * i / n_anchor + rng.uniform(-0.2, 0.2)
            p = 60.0 * np.array([np.cos(th), np.sin(th), 0.0])
        else:
            v = rng.normal(size=3)
            p = 60.0 * v / np.linalg.norm(v)
        b.add_node(f"A{i}", p, fixed=True)
        anchors.append(p)
    for i in range(n_free):
        p = rng.uniform(-25.0, 25.0, size=3)
        if dim == 2:
            p[2] = 0.0
        b.add_node(f"N{i}", p)
        free.append(p)
    edges = set()

    def link(a, c, pa, pc):
        key = tuple(sorted((a, c)))
        if key in edges:
            return
        edges.add(key)
        length = float(np.linalg.norm(pa - pc))
        b.add_string(f"s{len(edges) - 1}", a, c, modulus=float(rng.uniform(500, 1500)),
                     radius=float(rng.uniform(0.3, 0.7)),
                     rest_length=length * float(rng.uniform(0.94, 0.98)))

    for i, p in enumerate(free):
        near = np.argsort([np.linalg.norm(p - a) for a in anchors])[: 3 if dim == 2 else 4]
        for j in near:
            link(f"N{i}", f"A{j}", p, anchors[j])
    for _ in range(n_links):
        i, j = rng.choice(n_free, 2, replace=False)
        link(f"N{i}", f"N{j}", free[i], free[j])
    for i in range(n_free):
        f = rng.normal(size=3) * load_scale
        if dim == 2:
            f[2] = 0.0
        b.add_load(f"N{i}", f)
    return b.finalize()


@pytest.fixture(scope="session")
def v_model():
    return v_pair_builder().finalize()


@pytest.fixture(scope="session")
def make_random_network():
    return random_network


@pytest.fixture(scope="session")
def v_builder():
    return v_pair_builder


EA = 1000.0 * np.pi * 0.25          # N: E = 1000 MPa, r = 0.5 mm


def v_closed_form(half_span=40.0, rest=50.0, load=10.0, ea=EA):
    """Hub depth y, string length L and tension T of the symmetric V."""
    def balance(y):
        L = np.hypot(half_span, y)
        return 2.0 * ea / rest * (L - rest) * y / L - load
    y = brentq(balance, np.sqrt(rest ** 2 - half_span ** 2) + 1e-9, 200.0, xtol=1e-14)
    L = np.hypot(half_span, y)
    return y, L, ea / rest * (L - rest)


# --- inference targets (module scope: each test module gets its own) ---------------
EEA_TINY = dict(population=6, stagnation=2, max_generations=4, candidates=40, heldout=12,
                max_iter=400, candidate_max_iter=400)   # a tiny estimation–exploration run


@pytest.fixture(scope="module")
def target_a():
    from ti_tendon.inference.targets import load_target
    return load_target("a")


@pytest.fixture(scope="module")
def lattice_a(target_a):
    from ti_tendon.inference.lattice import build_lattice
    return build_lattice(target_a)


@pytest.fixture(scope="module")
def winslow():
    from ti_tendon.inference.targets import load_target
    return load_target("winslow")

"""Inference targets: a hidden planar network plus its declared inference setup.

A target is an ordinary model file (see the README's model-file contract) with
one more section, ``[inference]``, that says which nodes are the inputs (where
test forces are applied), which are grounded (where reactions are measured)
and how tests are drawn::

    [inference]
    inputs   = ["apex"]                 # loaded nodes, free, on the lattice grid
    grounded = ["foot_l", "foot_r"]     # must be exactly the model's fixed nodes
    tests    = "systematic"             # default test kind: "systematic" | "random"
    lattice  = { modulus = 1000.0, area = 0.1 }   # optional: E (MPa), A (mm²) of
                                                  # the 5x5 lattice links (default:
                                                  # the target's first string's)
    # systematic tests: every magnitude (N) x every angle (degrees from +x,
    # counter-clockwise), magnitude-major order, the same force at every input
    systematic = { magnitudes = [0.5, 1.0, 1.5], angles = [45.0, 90.0, 135.0] }
    # random tests: a magnitude uniform in [lo, hi] (N) drawn independently for
    # each input, and a direction: either an angle uniform in [lo, hi] degrees
    # (the same angle at every input) ...
    random = { magnitude = [0.5, 1.5], angle = [45.0, 135.0] }
    # ... or direction = "tendon": each input is pulled along its (single)
    # input string, away from the network, as in the target's rest shape
    # random = { magnitude = [0.1, 1.0], direction = "tendon", downward = true }
    # optional GA settings for this target (any `GAConfig` field), e.g.
    ga = { population = 32 }

``downward = true`` (random, tendon direction) requires every input force to
point downward (negative y) and is checked when the target is loaded.

Rules checked by `load_target` (each violation is one `ModelError` line naming
the file and the entry): the network is planar (z = 0) and has no bones; the
inputs and grounded nodes exist, are disjoint, the grounded ones are exactly the
model's fixed nodes and the inputs are free; every input and grounded node lies
on a point of the 5 x 5 grid spanning the target's bounding box (that is where
the lattice has its nodes); magnitudes are positive and finite, ranges are
``[lo, hi]`` with ``lo <= hi``; no unknown keys.

A *test* (a "force set") is an array ``(n_inputs, 3)`` of forces in N, one per
input node in ``inputs`` order; a batch of tests is ``(T, n_inputs, 3)``.  The
target's response to a test is the reaction force at each grounded node,
``(T, n_grounded, 3)``, from a full-precision solve (`Target.observe`).

Bundled targets (``ti_tendon/data/targets/``): ``a`` and ``winslow``; see their
files for the geometry and the reasoning behind it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model import BONE, STRING, Model, ModelError
from .loads import nodal_loads

TARGETS_DIR = Path(__file__).resolve().parent.parent / "data" / "targets"
GRID = 5                      # lattice nodes per side (paper: 5 x 5)
TEST_SPACES = ("declared", "vertical")   # see Target.random_test
_KEYS = {"inputs", "grounded", "tests", "lattice", "systematic", "random", "ga"}
_SYS_KEYS = {"magnitudes", "angles"}
_RND_KEYS = {"magnitude", "angle", "direction", "downward"}
_LAT_KEYS = {"modulus", "area"}


def bundled_targets() -> list[str]:
    """Names of the bundled targets (``a``, ``winslow``)."""
    return sorted(p.stem for p in TARGETS_DIR.glob("*.toml"))


def target_path(name_or_path) -> Path:
    """The file of a bundled target name, or the given path."""
    p = Path(name_or_path)
    if p.suffix == "" and (TARGETS_DIR / f"{p.name}.toml").is_file() and not p.exists():
        return TARGETS_DIR / f"{p.name}.toml"
    return p


@dataclass(frozen=True)
class Target:
    """A hidden network and its inference setup (see the module docstring)."""

    model: Model
    name: str
    inputs: tuple[str, ...]
    grounded: tuple[str, ...]
    input_index: np.ndarray          # (n_inputs,) user-node indices in `model`
    grounded_index: np.ndarray       # (n_grounded,)
    box: np.ndarray                  # (2, 2) [[xmin, ymin], [xmax, ymax]] mm
    grid_rc: dict                    # node name -> (row, col) on the 5x5 grid
    lattice_modulus: float           # MPa
    lattice_area: float              # mm²
    default_tests: str               # "systematic" or "random"
    systematic: dict | None          # {"magnitudes": [...], "angles": [...]}
    random: dict | None              # {"magnitude": [lo, hi], "angle": [lo, hi] | None,
                                     #  "direction": "angle" | "tendon", "downward": bool}
    tendon_dir: np.ndarray | None = None   # (n_inputs, 3) unit pull directions ("tendon")
    ga: dict = field(default_factory=dict)  # GAConfig overrides declared by the target
    source: str | None = None
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_grounded(self) -> int:
        return len(self.grounded)

    # ---- tests -------------------------------------------------------------
    def systematic_tests(self) -> np.ndarray:
        """All systematic tests, (n, n_inputs, 3): magnitude-major, then angle."""
        if self.systematic is None:
            raise ModelError("[inference] has no 'systematic' tests", self.source)
        out = []
        for mag in self.systematic["magnitudes"]:
            for ang in self.systematic["angles"]:
                a = math.radians(ang)
                f = mag * np.array([math.cos(a), math.sin(a), 0.0])
                out.append(np.tile(f, (self.n_inputs, 1)))
        return np.array(out).reshape(-1, self.n_inputs, 3)

    def random_test(self, rng: np.random.Generator, space: str = "declared") -> np.ndarray:
        """One random test (n_inputs, 3) drawn from ``rng`` (always the same
        number of draws: n_inputs magnitudes, then one angle when angular).

        ``space``: ``"declared"`` — the ``[inference] random`` directions;
        ``"vertical"`` — the paper's §II-E candidates, "vertical tension at the
        input nodes": the same magnitudes, every force along ±y (the sign of
        the declared directions' mean vertical component; downward on
        ``winslow``).  The draws are the same in both spaces."""
        if self.random is None:
            raise ModelError("[inference] has no 'random' tests", self.source)
        if space not in TEST_SPACES:
            raise ValueError(f"space must be one of {TEST_SPACES}")
        lo, hi = self.random["magnitude"]
        mags = rng.uniform(lo, hi, size=self.n_inputs)
        if self.random["direction"] == "tendon":
            dirs = self.tendon_dir
        else:
            alo, ahi = self.random["angle"]
            a = math.radians(float(rng.uniform(alo, ahi)))
            dirs = np.tile([math.cos(a), math.sin(a), 0.0], (self.n_inputs, 1))
        if space == "vertical":
            dirs = np.tile([0.0, self.vertical_sign(), 0.0], (self.n_inputs, 1))
        return mags[:, None] * dirs

    def vertical_sign(self) -> float:
        """+1 or −1: the sign of the declared random directions' vertical
        component (the direction of the ``"vertical"`` test space)."""
        if self.random["direction"] == "tendon":
            y = float(np.mean(self.tendon_dir[:, 1]))
        else:
            y = math.sin(math.radians(0.5 * sum(self.random["angle"])))
        return -1.0 if y < 0 else 1.0

    def random_tests(self, rng: np.random.Generator, n: int,
                     space: str = "declared") -> np.ndarray:
        """``n`` random tests (n, n_inputs, 3), drawn one after another."""
        return np.array([self.random_test(rng, space) for _ in range(n)]).reshape(
            -1, self.n_inputs, 3)

    def test_kinds(self) -> list[str]:
        return [k for k in ("systematic", "random") if getattr(self, k) is not None]

    # ---- the black box -----------------------------------------------------
    def loads(self, tests) -> np.ndarray:
        """Nodal loads (T, n_user_nodes, 3) on the target for tests (T, n_inputs, 3)."""
        return nodal_loads(tests, self.input_index, self.model.n_user_nodes)

    def observe(self, tests, tol: float = 1e-8, max_iter: int = 200_000) -> np.ndarray:
        """Run tests (T, n_inputs, 3) on the hidden network: reactions at the
        grounded nodes (T, n_grounded, 3), N.  Raises `ModelError` if the target
        does not reach equilibrium under a test (an ill-posed target)."""
        from ..solver import solve

        tests = np.asarray(tests, float).reshape(-1, self.n_inputs, 3)
        if tests.shape[0] == 0:
            return np.zeros((0, self.n_grounded, 3))
        res = solve(self.model, loads=self.loads(tests), tol=tol, max_iter=max_iter)
        if not res.converged.all():
            k = int(np.nonzero(~res.converged)[0][0])
            why = res.diagnostics(k).get("why", "no equilibrium found")
            raise ModelError(f"the target does not reach equilibrium under test "
                             f"{tests[k, :, :2].round(4).tolist()}: {why}", self.source)
        reac = res.reaction[:, self.grounded_index]
        if np.any(np.linalg.norm(reac, axis=2) < 1e-9):
            raise ModelError("a grounded node carries no reaction under a test "
                             "(its relative error would be undefined)", self.source)
        return reac

    def solve(self, tests, tol: float = 1e-8, max_iter: int = 200_000):
        """The full `Result` of the target under tests (for drawing)."""
        from ..solver import solve
        return solve(self.model, loads=self.loads(tests), tol=tol, max_iter=max_iter)


# ---- parsing ---------------------------------------------------------------
def _err(msg, source):
    return ModelError(f"[inference] {msg}", source)


def _names(value, what, model, source) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise _err(f"'{what}' must be a non-empty list of node names", source)
    for v in value:
        if v not in model.node_names:
            raise _err(f"'{what}': unknown node {v!r}", source)
    if len(set(value)) != len(value):
        raise _err(f"'{what}' lists a node twice", source)
    return tuple(value)


def _number(value, what, source, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _err(f"{what} must be a finite number, got {value!r}", source)
    if positive and value <= 0:
        raise _err(f"{what} must be positive, got {value!r}", source)
    return float(value)


def _range(value, what, source, positive=False) -> list[float]:
    if not isinstance(value, list) or len(value) != 2:
        raise _err(f"{what} must be [lo, hi], got {value!r}", source)
    lo, hi = (_number(v, what, source, positive) for v in value)
    if lo > hi:
        raise _err(f"{what} must be [lo, hi] with lo <= hi, got {value!r}", source)
    return [lo, hi]


def _table(value, what, keys, source) -> dict:
    if not isinstance(value, dict):
        raise _err(f"'{what}' must be a table", source)
    unknown = sorted(set(value) - keys)
    if unknown:
        raise _err(f"'{what}': unknown key(s) {', '.join(unknown)}", source)
    return value


def _inference_section(model: Model) -> dict:
    """The ``[inference]`` table: present, a table, known keys, inputs and grounded."""
    source = model.source
    spec = model.extras.get("inference")
    if spec is None:
        raise ModelError("no [inference] section: a target needs 'inputs' and 'grounded' "
                         "nodes (see docs/inference.md)", source)
    if not isinstance(spec, dict):
        raise _err("must be a table", source)
    unknown = sorted(set(spec) - _KEYS)
    if unknown:
        raise _err(f"unknown key(s) {', '.join(unknown)}", source)
    for req in ("inputs", "grounded"):
        if req not in spec:
            raise _err(f"missing '{req}'", source)
    return spec


def _check_planar(model: Model) -> None:
    """A target is a planar string network: no bones, no segments, z = 0."""
    source = model.source
    if any(e.kind == BONE for e in model.elements):
        raise ModelError("a planar inference target cannot have bones", source)
    if model.n_nodes != model.n_user_nodes:
        raise ModelError("a planar inference target cannot have segmented strings", source)
    if np.any(np.abs(model.positions[:, 2]) > 1e-9):
        raise ModelError("a planar inference target must lie in the plane z = 0", source)


def _roles(spec: dict, model: Model) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(inputs, grounded): existing, disjoint, grounded = the fixed nodes."""
    source = model.source
    inputs = _names(spec["inputs"], "inputs", model, source)
    grounded = _names(spec["grounded"], "grounded", model, source)
    both = set(inputs) & set(grounded)
    if both:
        raise _err(f"node {sorted(both)[0]!r} is both an input and grounded", source)
    fixed = {model.node_names[i] for i in np.nonzero(model.fixed[: model.n_user_nodes])[0]}
    if set(grounded) != fixed:
        extra = sorted(fixed - set(grounded)) or sorted(set(grounded) - fixed)
        raise _err(f"'grounded' must be exactly the fixed nodes (check {extra[0]!r})", source)
    return inputs, grounded


def _grid(model: Model, names) -> tuple[np.ndarray, dict]:
    """The bounding box (2, 2) mm and the (row, col) of each named node on its
    `GRID` x `GRID` grid; `ModelError` for a node off the grid."""
    source = model.source
    pos = model.positions
    box = np.array([pos[:, :2].min(axis=0), pos[:, :2].max(axis=0)])
    size = box[1] - box[0]
    if np.any(size <= 1e-9):
        raise ModelError("the target's bounding box has zero width or height", source)
    grid_rc = {}
    for nm in names:
        p = pos[model.node_index(nm), :2]
        cr = (p - box[0]) / size * (GRID - 1)
        near = np.rint(cr)
        if np.any(np.abs(cr - near) * size / (GRID - 1) > 1e-6 * size.max()):
            gp = box[0] + near * size / (GRID - 1)
            raise _err(f"node {nm!r} at {p.round(6).tolist()} is not on the {GRID}x{GRID} "
                       f"grid of the bounding box (nearest grid point {gp.round(6).tolist()})",
                       source)
        grid_rc[nm] = (int(near[1]), int(near[0]))      # (row, col)
    return box, grid_rc


def _lattice_material(spec: dict, model: Model) -> tuple[float, float]:
    """(E MPa, A mm²) of the lattice links: declared, else the first string's."""
    source = model.source
    strings = [e for e in model.elements if e.kind == STRING]
    lat = _table(spec.get("lattice", {}), "lattice", _LAT_KEYS, source)
    if "modulus" in lat:
        modulus = _number(lat["modulus"], "lattice.modulus", source, positive=True)
    elif strings:
        modulus = strings[0].modulus
    else:
        raise _err("'lattice' needs a modulus (the target has no strings)", source)
    if "area" in lat:
        area = _number(lat["area"], "lattice.area", source, positive=True)
    elif strings:
        area = strings[0].area
    else:
        raise _err("'lattice' needs an area (the target has no strings)", source)
    return modulus, area


def _systematic(value, source) -> dict:
    s = _table(value, "systematic", _SYS_KEYS, source)
    for req in ("magnitudes", "angles"):
        if req not in s or not isinstance(s[req], list) or not s[req]:
            raise _err(f"'systematic.{req}' must be a non-empty list of numbers", source)
    return {"magnitudes": [_number(v, "systematic.magnitudes", source, True)
                           for v in s["magnitudes"]],
            "angles": [_number(v, "systematic.angles", source) for v in s["angles"]]}


def _tendon_directions(model: Model, inputs, downward: bool) -> np.ndarray:
    """(n_inputs, 3) unit pulls along each input's single string, away from
    the network (``downward``: each must point down)."""
    source, pos = model.source, model.positions
    dirs = []
    for nm in inputs:
        i = model.node_index(nm)
        touching = [e for e in model.elements if i in e.nodes]
        if len(touching) != 1:
            raise _err(f"direction = \"tendon\" needs input {nm!r} to have exactly "
                       f"one string, it has {len(touching)}", source)
        a, b = touching[0].nodes
        other = b if a == i else a
        d = pos[i] - pos[other]
        dirs.append(d / np.linalg.norm(d))
    tendon_dir = np.array(dirs)
    if downward and np.any(tendon_dir[:, 1] >= 0):
        k = int(np.nonzero(tendon_dir[:, 1] >= 0)[0][0])
        raise _err(f"random.downward: input {inputs[k]!r} is not pulled downward "
                   "along its tendon", source)
    return tendon_dir


def _random(value, model: Model, inputs) -> tuple[dict, np.ndarray | None]:
    """The ``random`` table and, for ``direction = "tendon"``, the directions."""
    source = model.source
    r = _table(value, "random", _RND_KEYS, source)
    if "magnitude" not in r:
        raise _err("'random' needs 'magnitude = [lo, hi]'", source)
    mag = _range(r["magnitude"], "random.magnitude", source, positive=True)
    direction = r.get("direction", "angle")
    if direction not in ("angle", "tendon"):
        raise _err(f"random.direction must be \"angle\" or \"tendon\", got {direction!r}",
                   source)
    downward = r.get("downward", False)
    if not isinstance(downward, bool):
        raise _err("random.downward must be true or false", source)
    angle = tendon_dir = None
    if direction == "angle":
        if "angle" not in r:
            raise _err("'random' needs 'angle = [lo, hi]' (degrees) or "
                       "direction = \"tendon\"", source)
        angle = _range(r["angle"], "random.angle", source)
        if downward and not (angle[0] > 180 and angle[1] < 360):
            raise _err("random.downward needs angles within (180, 360) degrees", source)
    else:
        if "angle" in r:
            raise _err("random: give 'angle' or direction = \"tendon\", not both", source)
        tendon_dir = _tendon_directions(model, inputs, downward)
    return ({"magnitude": mag, "angle": angle, "direction": direction, "downward": downward},
            tendon_dir)


def _ga(value, source) -> dict:
    """The target's `GAConfig` overrides, checked by building one."""
    import dataclasses

    from .config import GAConfig
    names = {f.name for f in dataclasses.fields(GAConfig)}
    ga = dict(_table(value, "ga", names, source))
    try:
        GAConfig(**ga)
    except (TypeError, ValueError) as exc:
        raise _err(f"ga: {exc}", source) from None
    return ga


def target_from_model(model: Model, name: str | None = None) -> Target:
    """Check a model's ``[inference]`` section and build a `Target`."""
    source = model.source
    spec = _inference_section(model)
    _check_planar(model)
    inputs, grounded = _roles(spec, model)
    box, grid_rc = _grid(model, inputs + grounded)
    modulus, area = _lattice_material(spec, model)
    systematic = _systematic(spec["systematic"], source) if "systematic" in spec else None
    random, tendon_dir = _random(spec["random"], model, inputs) if "random" in spec else (
        None, None)
    ga = _ga(spec["ga"], source) if "ga" in spec else {}
    if systematic is None and random is None:
        raise _err("declares no tests: add 'systematic' and/or 'random'", source)
    default = spec.get("tests", "systematic" if systematic is not None else "random")
    if default not in ("systematic", "random") or (
            default == "systematic" and systematic is None) or (
            default == "random" and random is None):
        raise _err(f"'tests' must name a declared test kind, got {default!r}", source)
    return Target(model=model, name=name or model.name, inputs=inputs, grounded=grounded,
                  input_index=np.array([model.node_index(n) for n in inputs]),
                  grounded_index=np.array([model.node_index(n) for n in grounded]),
                  box=box, grid_rc=grid_rc, lattice_modulus=modulus, lattice_area=area,
                  default_tests=default, systematic=systematic, random=random,
                  tendon_dir=tendon_dir, ga=ga, source=source)


def load_target(name_or_path) -> Target:
    """A bundled target by name (``a``, ``winslow``) or a target file.

    Raises `ModelError` with one line naming the file and the problem."""
    path = target_path(name_or_path)
    if not path.exists():
        names = ", ".join(bundled_targets())
        raise ModelError(f"no such target file (bundled targets: {names})", str(name_or_path))
    from ..model_file import load_model

    model = load_model(path)
    return target_from_model(model, name=path.stem)   # the file's stem names its outputs


# ---- a target sent to worker processes -----------------------------------------------
_SENT = {}   # per process: targets by payload key (in-memory ones: this process only)


def target_payload(target: Target) -> dict:
    """What a worker task needs to rebuild ``target`` anywhere: its file's text
    (a target built in memory is kept in this process and cannot travel)."""
    import hashlib

    text = Path(target.source).read_text() if target.source else None
    key = hashlib.sha256(text.encode()).hexdigest()[:16] if text else f"mem-{id(target)}"
    if text is None:
        _SENT[key] = target
    return {"key": key, "name": target.name, "source": target.source, "text": text}


def target_from_payload(payload: dict) -> Target:
    """The `Target` of a `target_payload`, rebuilt once per process."""
    got = _SENT.get(payload["key"])
    if got is None:
        import tomllib

        from ..errors import StudyError
        from ..model_file import model_from_dict

        if payload["text"] is None:
            raise StudyError("a target built in memory cannot be sent to worker processes: "
                             "use workers=1 or a target file")
        model = model_from_dict(tomllib.loads(payload["text"]), payload["source"])
        got = _SENT[payload["key"]] = target_from_model(model, payload["name"])
    return got

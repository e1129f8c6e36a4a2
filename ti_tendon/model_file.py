"""The model file format (TOML): parsing and writing it (the files themselves are
written atomically by `ti_tendon.artifacts`).

The file format is the contract in the README.  Files are data: parsed with
`tomllib`, never executed.  Every problem raises `ModelError` whose one-line
message names the file and the entry.  Sections other than the model itself
(e.g. ``[inference]``) are kept, unparsed, in ``model.extras`` for the
modules that own them.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np

from .builder import ModelBuilder
from .model import BONE, ROD, STRING, Model, ModelError
from .physics import LAWS, SHAPES, SPHERE

_NODE_KEYS = {"name", "position", "fixed", "plane"}
_ELEM_KEYS = {"name", "nodes", "modulus", "radius", "area", "rest_length", "segments"}
# strings only: the tendon law and every law's parameters (ti_tendon.physics.LAWS)
_LAW_KEYS = ("law",) + tuple(dict.fromkeys(n for law in LAWS.values() for n in law.names))
_BONE_KEYS = {"name", "nodes", "radius", "modulus", "shape"}   # shape: physics.SHAPES
_LOAD_KEYS = {"node", "force"}
_TOP_KEYS = {"name", "nodes", "strings", "rods", "bones", "loads"}
# Sections other modules read (kept unparsed in model.extras); anything else is a typo.
EXTENSION_KEYS = {"description", "inference", "case", "lattice"}


def _table_list(doc, key, source):
    value = doc.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ModelError(f"[[{key}]] must be an array of tables", source)
    return value


def _check_keys(entry, allowed, what, source):
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise ModelError(f"{what}: unknown field(s) {', '.join(unknown)}", source)


def _two_names(nodes, what, source):
    if not isinstance(nodes, list) or len(nodes) != 2 or not all(isinstance(n, str) for n in nodes):
        raise ModelError(f"{what}: nodes must be a list of two node names", source)
    return nodes


def model_from_dict(doc: dict, source: str | None = None) -> Model:
    """Build a `Model` from a parsed model document (the TOML's tables)."""
    if not isinstance(doc, dict):
        raise ModelError("a model must be a table", source)
    b = ModelBuilder(str(doc.get("name", Path(source).stem if source else "model")), source)
    for k, v in doc.items():
        if k in EXTENSION_KEYS:
            b.extras[k] = v
        elif k not in _TOP_KEYS:
            raise ModelError(f"unknown section or key {k!r} (known: "
                             f"{', '.join(sorted(_TOP_KEYS | EXTENSION_KEYS))})", source)
    for n, entry in enumerate(_table_list(doc, "nodes", source)):
        what = f"node {entry.get('name', f'#{n + 1}')!r}"
        _check_keys(entry, _NODE_KEYS, what, source)
        for req in ("name", "position"):
            if req not in entry:
                raise ModelError(f"{what}: missing '{req}'", source)
        b.add_node(entry["name"], entry["position"], fixed=entry.get("fixed", False),
                   plane=entry.get("plane"))
    for key, add in (("strings", b.add_string), ("rods", b.add_rod)):
        singular = key[:-1]
        for n, entry in enumerate(_table_list(doc, key, source)):
            what = f"{singular} {entry.get('name', f'#{n + 1}')!r}"
            allowed = (_ELEM_KEYS | set(_LAW_KEYS) if key == "strings"
                       else _ELEM_KEYS - {"segments"})
            _check_keys(entry, allowed, what, source)
            for req in ("name", "nodes", "modulus"):
                if req not in entry:
                    raise ModelError(f"{what}: missing '{req}'", source)
            nodes = _two_names(entry["nodes"], what, source)
            kw = {k: entry[k] for k in ("radius", "area", "rest_length") if k in entry}
            if key == "strings":
                kw.update({k: entry[k] for k in ("segments", *_LAW_KEYS) if k in entry})
            add(entry["name"], nodes[0], nodes[1], entry["modulus"], **kw)
    for n, entry in enumerate(_table_list(doc, "bones", source)):
        what = f"bone {entry.get('name', f'#{n + 1}')!r}"
        _check_keys(entry, _BONE_KEYS, what, source)
        for req in ("name", "nodes", "radius"):
            if req not in entry:
                raise ModelError(f"{what}: missing '{req}'", source)
        shape = entry.get("shape", "capsule")
        if not isinstance(shape, str) or shape not in SHAPES:
            raise ModelError(f"{what}: shape must be one of {', '.join(map(repr, SHAPES))}, "
                             f"got {shape!r}", source)
        if SHAPES[shape].nodes == 1:   # a sphere: nodes = [centre], no rod, no modulus
            nodes = entry["nodes"]
            if not (isinstance(nodes, list) and len(nodes) == 1 and isinstance(nodes[0], str)):
                raise ModelError(f"{what}: a {shape} names one node, nodes = [\"centre\"]",
                                 source)
            if "modulus" in entry:
                raise ModelError(f"{what}: a {shape} has no rod, so no modulus", source)
            b.add_sphere(entry["name"], nodes[0], entry["radius"])
            continue
        nodes = _two_names(entry["nodes"], what, source)
        b.add_bone(entry["name"], nodes[0], nodes[1], entry["radius"], shape=shape,
                   **({"modulus": entry["modulus"]} if "modulus" in entry else {}))
    for n, entry in enumerate(_table_list(doc, "loads", source)):
        what = f"load #{n + 1}"
        _check_keys(entry, _LOAD_KEYS, what, source)
        for req in ("node", "force"):
            if req not in entry:
                raise ModelError(f"{what}: missing '{req}'", source)
        if not isinstance(entry["node"], str):
            raise ModelError(f"{what}: node must be a node name", source)
        b.add_load(entry["node"], entry["force"])
    return b.finalize()


MODELS_DIR = Path(__file__).resolve().parent / "data" / "models"


def bundled_models() -> list[str]:
    """Names of the bundled model files (``v_pair``, ``wrap``)."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def model_path(name_or_path) -> Path:
    """The file of a bundled model's name (``"v_pair"``, ``"wrap.toml"``), from
    any folder; otherwise the given path.  A file that exists wins over the name."""
    p = Path(name_or_path)
    if not p.exists() and p.parent == Path("."):
        bundled = MODELS_DIR / (p.name if p.suffix == ".toml" else f"{p.name}.toml")
        if bundled.is_file():
            return bundled
    return p


def load_model(path) -> Model:
    """Read a TOML model file, or a bundled model by name (`model_path`).
    Raises `ModelError` (one line) on any problem."""
    given = str(path)
    path = model_path(path)
    source = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ModelError(f"no such file (bundled models: {', '.join(bundled_models())})",
                         given) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"cannot read: {exc}", source) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"TOML syntax error: {exc}", source) from None
    return model_from_dict(doc, source)


def _fmt(x: float) -> str:
    return repr(float(x))


def _vec(v) -> str:
    return "[" + ", ".join(_fmt(c) for c in v) + "]"


def model_to_toml(model: Model, *, loads=None, positions=None, rest_length=None,
                  header: str = "") -> str:
    """A model file for ``model`` (optionally with other user-node positions,
    loads (n_user, 3) or named rest lengths), which `load_model` reads back to the
    same model.  Extra sections in ``model.extras`` that are plain data are kept."""
    pos = model.positions if positions is None else np.asarray(positions, float)
    rest = model.named_rest_lengths() if rest_length is None else np.asarray(rest_length, float)
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    lines.append(f"name = {json.dumps(model.name)}")
    for k, v in model.extras.items():
        if not k.startswith("_") and not isinstance(v, (dict, list)):
            lines.append(f"{k} = {json.dumps(v)}")
    for i, name in enumerate(model.node_names):
        lines += ["", "[[nodes]]", f"name = {json.dumps(name)}", f"position = {_vec(pos[i])}"]
        if model.fixed[i]:
            lines.append("fixed = true")
        if np.any(model.plane_normal[i] != 0):
            lines.append(f"plane = {{ point = {_vec(model.plane_point[i])}, "
                         f"normal = {_vec(model.plane_normal[i])} }}")
    names = model.node_names
    for k, e in enumerate(model.elements):
        a, b = names[e.nodes[0]], names[e.nodes[1]]
        if e.kind == BONE:
            lines += ["", "[[bones]]", f"name = {json.dumps(e.name)}",
                      f"nodes = [{json.dumps(a)}, {json.dumps(b)}]",
                      f"radius = {_fmt(e.radius)}", f"modulus = {_fmt(e.modulus)}"]
            if e.shape != "capsule":
                lines.append(f"shape = {json.dumps(e.shape)}")
            continue
        lines += ["", "[[strings]]" if e.kind == STRING else "[[rods]]",
                  f"name = {json.dumps(e.name)}", f"nodes = [{json.dumps(a)}, {json.dumps(b)}]",
                  f"modulus = {_fmt(e.modulus)}", f"area = {_fmt(e.area)}",
                  f"rest_length = {_fmt(rest[k])}"]
        if e.segments > 1:
            lines.append(f"segments = {e.segments}")
        if e.law != "linear":
            lines += [f"law = {_toml_value(e.law)}"] + [
                f"{k} = {_fmt(v)}" for k, v in e.law_parameters.items()]
    for c, kind in enumerate(model.bone_kind):
        if kind == SPHERE:
            lines += ["", "[[bones]]", f"name = {json.dumps(model.bone_names[c])}",
                      f"nodes = [{json.dumps(names[model.bone_nodes[c, 0]])}]",
                      f"radius = {_fmt(model.bone_radius[c])}", 'shape = "sphere"']
    load = model.loads if loads is None else np.asarray(loads, float)
    for i in range(model.n_user_nodes):
        if np.any(load[i] != 0):
            lines += ["", "[[loads]]", f"node = {json.dumps(names[i])}",
                      f"force = {_vec(load[i])}"]
    for k, v in model.extras.items():
        if not k.startswith("_") and isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _fmt(v) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")

"""`ModelBuilder`: a network described in a user's terms — named nodes,
strings, rods, bones and loads — checked as it is written, and finalized into
the immutable `ti_tendon.model.Model` (see that module for what finalizing
decides: particles, contact, element numbering).  Units: mm, N, MPa."""
from __future__ import annotations

import math

import numpy as np

from .errors import ModelError
from .model import BONE_MODULUS, Element, Model, _readonly, _replace, internal_rest, law_arrays
from .physics import BONE, KIND_NAMES, LAWS, ROD, SHAPES, SPHERE, STRING


def _is_number(x) -> bool:
    """A real number, not text or a boolean (``"1000"`` and ``true`` are mistakes,
    not numbers: NumPy and ``float`` would silently coerce them)."""
    return (isinstance(x, (int, float, np.integer, np.floating))
            and not isinstance(x, (bool, np.bool_)))


def _finite_vector(value, what: str, source) -> np.ndarray:
    if isinstance(value, np.ndarray):
        numeric = value.dtype.kind in "iuf"
    else:
        numeric = (isinstance(value, (list, tuple)) and all(_is_number(c) for c in value))
    if not numeric:
        quoted = isinstance(value, (list, tuple)) and any(isinstance(c, str) for c in value)
        raise ModelError(f"{what} must be 2 or 3 numbers, got {value!r}"
                         + (" (numbers in quotes are text)" if quoted else ""), source)
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ModelError(f"{what} must be 2 or 3 numbers, got {value!r}", source) from None
    if arr.size not in (2, 3):
        raise ModelError(f"{what} must be 2 or 3 numbers, got {value!r}", source)
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{what} must be finite, got {value!r}", source)
    return np.pad(arr, (0, 3 - arr.size))


def _positive(value, what: str, source) -> float:
    if isinstance(value, str):
        raise ModelError(f"{what} must be a positive number, got the text {value!r} "
                         "(numbers in quotes are text)", source)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{what} must be a positive number, got {value!r}", source) from None
    if isinstance(value, bool) or not math.isfinite(v) or v <= 0:
        raise ModelError(f"{what} must be a positive finite number, got {value!r}", source)
    return v


def _shape(shape, where, nodes) -> None:
    """Check a bone's shape name (`ti_tendon.physics.SHAPES`) for a bone of ``nodes`` nodes."""
    if not isinstance(shape, str) or shape not in SHAPES:
        raise ModelError(f"shape must be one of {', '.join(map(repr, SHAPES))}, got {shape!r}",
                         where)
    if SHAPES[shape].nodes != nodes:
        raise ModelError(f"a {shape} bone names {SHAPES[shape].nodes} node(s), got {nodes}"
                         + (" (a sphere: add_sphere, or nodes = [centre] in a file)"
                            if shape == "sphere" else ""), where)


class ModelBuilder:
    """Build a `Model` in code.

    >>> b = ModelBuilder("V")
    >>> b.add_node("left", [-40, 0], fixed=True); b.add_node("right", [40, 0], fixed=True)
    >>> b.add_node("hub", [0, -30])
    >>> b.add_string("l", "left", "hub", modulus=1000, radius=0.5)
    >>> b.add_string("r", "right", "hub", modulus=1000, radius=0.5)
    >>> b.add_load("hub", [0, -10])
    >>> model = b.finalize()

    Every ``add_*`` raises `ModelError` (one line naming the entry) on bad input.
    ``source`` (a file name) prefixes messages when the builder reads a file.
    """

    def __init__(self, name: str = "model", source: str | None = None):
        self.name = name
        self.source = source
        self._nodes: list[dict] = []
        self._node_index: dict[str, int] = {}
        self._elements: list[Element] = []
        self._loads: list[tuple[int, np.ndarray]] = []
        self._spheres: list[tuple[str, int, float]] = []   # (name, centre node, radius)
        self.extras: dict = {}

    def _where(self, entry: str) -> str:
        return f"{self.source}: {entry}" if self.source else entry

    # --- nodes -------------------------------------------------------------
    def add_node(self, name: str, position, fixed: bool = False, plane=None) -> int:
        """Add a node at ``position`` (2 or 3 numbers, mm; z = 0 when 2).

        ``fixed``: grounded, its reaction is reported.  ``plane``: ``(point,
        normal)`` or ``{"point": .., "normal": ..}`` — the node stays on that plane.
        Returns the node's index.
        """
        where = self._where(f"node {name!r}")
        if not isinstance(name, str) or not name:
            raise ModelError(f"node name must be a non-empty string, got {name!r}", self.source)
        if name in self._node_index:
            raise ModelError("duplicate node name", where)
        pos = _finite_vector(position, "position", where)
        if not isinstance(fixed, bool):
            raise ModelError(f"fixed must be true or false, got {fixed!r}", where)
        point = normal = None
        if plane is not None:
            if isinstance(plane, dict):
                unknown = set(plane) - {"point", "normal"}
                if unknown or "normal" not in plane:
                    raise ModelError("plane needs 'normal' (and optional 'point') only", where)
                point, normal = plane.get("point", pos), plane["normal"]
            else:
                try:
                    point, normal = plane
                except (TypeError, ValueError):
                    raise ModelError("plane must be (point, normal)", where) from None
            point = _finite_vector(point, "plane point", where)
            normal = _finite_vector(normal, "plane normal", where)
            nn = np.linalg.norm(normal)
            if nn == 0:
                raise ModelError("plane normal must not be zero", where)
            normal = normal / nn
            if fixed:
                raise ModelError("a node cannot be both fixed and held to a plane", where)
        self._node_index[name] = len(self._nodes)
        self._nodes.append(dict(name=name, position=pos, fixed=fixed, point=point, normal=normal))
        return len(self._nodes) - 1

    def _node(self, name, where) -> int:
        if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
            if 0 <= name < len(self._nodes):
                return int(name)
            raise ModelError(f"node index {name} out of range", where)
        if name not in self._node_index:
            raise ModelError(f"unknown node {name!r}", where)
        return self._node_index[name]

    # --- elements ----------------------------------------------------------
    def _add_element(self, kind, name, a, b, modulus, radius, area, rest_length, segments,
                     capsule_radius=0.0) -> int:
        where = self._where(f"{KIND_NAMES[kind]} {name!r}")
        if not isinstance(name, str) or not name:
            raise ModelError(f"{KIND_NAMES[kind]} name must be a non-empty string, got {name!r}",
                             self.source)
        if any(e.name == name for e in self._elements) or any(
                sp[0] == name for sp in self._spheres):
            raise ModelError("duplicate element name", where)
        ia, ib = self._node(a, where), self._node(b, where)
        if ia == ib:
            raise ModelError("both ends are the same node (self-loop)", where)
        length = float(np.linalg.norm(self._nodes[ia]["position"] - self._nodes[ib]["position"]))
        if length <= 1e-12:
            raise ModelError("its nodes coincide (zero length)", where)
        modulus = _positive(modulus, "modulus", where)
        if area is not None and radius is not None and kind != BONE:
            raise ModelError("give radius or area, not both", where)
        if area is not None:
            area = _positive(area, "area", where)
        elif radius is not None:
            area = math.pi * _positive(radius, "radius", where) ** 2
        else:
            raise ModelError("needs a radius or an area", where)
        rest = length if rest_length is None else _positive(rest_length, "rest_length", where)
        if isinstance(segments, bool) or not isinstance(segments, (int, np.integer)) or segments < 1:
            raise ModelError(f"segments must be a whole number ≥ 1, got {segments!r}", where)
        if kind != STRING and segments != 1:
            raise ModelError("only strings can be segmented", where)
        self._elements.append(Element(name, kind, (ia, ib), modulus, area, rest, int(segments),
                                      float(capsule_radius)))
        return len(self._elements) - 1

    def add_string(self, name, a, b, modulus, radius=None, area=None, rest_length=None,
                   segments: int = 1, law: str = "linear", **law_params) -> int:
        """Tension-only elastic string from node ``a`` to ``b``.

        ``modulus`` MPa; ``radius`` mm or ``area`` mm²; ``rest_length`` mm
        (default: initial distance); ``segments``: the particles its path over
        the bones is reported at (exact strings, the default: a string wraps
        whatever ``segments`` says; the legacy chain, ``TI_TENDON_STRINGS=chain``,
        wraps only with ``segments`` > 1);
        ``law`` a name in `ti_tendon.physics.LAWS` with its parameters by name:
        'linear', or 'toe' (an exponential toe region up to the strain
        ``toe_strain``, default 0.03, shape ``toe_shape``, default 3, then linear
        with ``modulus``; see `ti_tendon.physics`).
        """
        where = self._where(f"string {name!r}")
        if not isinstance(law, str) or law not in LAWS:
            raise ModelError(f"law must be one of {', '.join(map(repr, LAWS))}, got {law!r}",
                             where)
        try:
            values = LAWS[law].values(law_params)
        except ValueError as exc:
            raise ModelError(f"law {law!r}: {exc}", where) from None
        k = self._add_element(STRING, name, a, b, modulus, radius, area, rest_length, segments)
        self._elements[k] = _replace(self._elements[k], law=law, law_params=values)
        return k

    def add_rod(self, name, a, b, modulus, radius=None, area=None, rest_length=None) -> int:
        """Two-sided elastic rod (tension and compression); fields as strings."""
        return self._add_element(ROD, name, a, b, modulus, radius, area, rest_length, 1)

    def add_bone(self, name, a, b, radius, modulus: float = BONE_MODULUS,
                 shape: str = "capsule") -> int:
        """Bone: an obstacle of ``radius`` mm about segment a–b — ``shape``
        'capsule' (the default) or 'cylinder' (infinite, about the line a–b;
        `ti_tendon.physics.SHAPES`) — and a stiff rod (area π r²).  A sphere is
        `add_sphere`."""
        where = self._where(f"bone {name!r}")
        _shape(shape, where, nodes=2)
        r = _positive(radius, "radius", where)
        k = self._add_element(BONE, name, a, b, modulus, r, None, None, 1, capsule_radius=r)
        self._elements[k] = _replace(self._elements[k], shape=shape)
        return k

    def add_sphere(self, name, node, radius) -> int:
        """Bone: a sphere of ``radius`` mm centred on ``node`` (no rod: hold the
        node fixed or by rods/bones).  Returns its index among the spheres."""
        where = self._where(f"bone {name!r}")
        if not isinstance(name, str) or not name:
            raise ModelError(f"bone name must be a non-empty string, got {name!r}", self.source)
        if any(e.name == name for e in self._elements) or any(
                sp[0] == name for sp in self._spheres):
            raise ModelError("duplicate element name", where)
        i = self._node(node, where)
        r = _positive(radius, "radius", where)
        self._spheres.append((name, i, r))
        return len(self._spheres) - 1

    def add_load(self, node, force) -> None:
        """A force (2 or 3 numbers, N) on a node; loads on one node add up."""
        where = self._where(f"load on {node!r}")
        i = self._node(node, where)
        force = _finite_vector(force, "force", where)
        if self._nodes[i]["fixed"]:
            # it would go straight into the node's reaction and load nothing
            raise ModelError("the node is fixed, so the load would only change its reaction; "
                             "load a free node", where)
        self._loads.append((i, force))

    # --- finalize ----------------------------------------------------------
    def _chains(self, order, pos: list, fixed: list, ppoint: list, pnormal: list) -> dict:
        """Each element's chain of internal elements, in ``order``: a string of
        ``segments`` gets ``segments − 1`` particles, evenly spaced on the straight
        line between its ends (appended to the node lists); returns the internal
        elements' ends and owners, each element's node path, and which user
        nodes belong to a string or end a bone."""
        n_user = len(self._nodes)
        in_string = np.zeros(n_user, bool)
        bone_end = np.zeros(n_user, bool)
        ends, owner, paths = [], [], []
        for k, e in enumerate(order):
            a, b = e.nodes
            path = [a]
            if e.kind == STRING:
                in_string[[a, b]] = True
                pa, pb = self._nodes[a]["position"], self._nodes[b]["position"]
                for s in range(1, e.segments):
                    pos.append(pa + (pb - pa) * s / e.segments)
                    fixed.append(False)
                    ppoint.append(np.zeros(3))
                    pnormal.append(np.zeros(3))
                    path.append(len(pos) - 1)
            if e.kind == BONE:
                bone_end[[a, b]] = True
            path.append(b)
            ends += [(path[s], path[s + 1]) for s in range(len(path) - 1)]
            owner += [k] * (len(path) - 1)
            paths.append(np.asarray(path, dtype=np.int32))
        return {"ends": ends, "owner": owner, "paths": paths, "in_string": in_string,
                "bone_end": bone_end}

    def finalize(self) -> Model:
        """Check the whole description and flatten it into a `Model`."""
        if not self._nodes:
            raise ModelError("the model has no nodes", self.source)
        if not self._elements:
            raise ModelError("the model has no strings, rods or bones", self.source)
        pos = [n["position"] for n in self._nodes]
        n_user = len(pos)
        fixed = [n["fixed"] for n in self._nodes]
        ppoint = [n["point"] if n["point"] is not None else np.zeros(3) for n in self._nodes]
        pnormal = [n["normal"] if n["normal"] is not None else np.zeros(3) for n in self._nodes]
        order = ([e for e in self._elements if e.kind == STRING]
                 + [e for e in self._elements if e.kind == ROD]
                 + [e for e in self._elements if e.kind == BONE])
        chains = self._chains(order, pos, fixed, ppoint, pnormal)
        ends, owner, paths = chains["ends"], chains["owner"], chains["paths"]
        in_string, bone_end = chains["in_string"], chains["bone_end"]
        per = lambda attr: np.array([getattr(order[k], attr) for k in owner], float)  # noqa: E731
        kind = [order[k].kind for k in owner]
        stiff = per("modulus") * per("area")
        rest = internal_rest([e.rest_length for e in order], [e.segments for e in order], owner)
        law, law_params = law_arrays(order, owner)
        n = len(pos)
        fixed = np.array(fixed, bool)
        contact = np.zeros(n, bool)
        contact[:n_user] = in_string & ~bone_end
        contact[n_user:] = True
        contact &= ~fixed
        loads = np.zeros((n, 3))
        for i, f in self._loads:
            loads[i] += f
        bones = [e for e in order if e.kind == BONE]
        spheres = self._spheres
        for name, i, _ in spheres:
            bone_end[i] = True
        contact[:n_user] &= ~bone_end   # (a sphere's centre lies inside it)
        # A node with a load but no element at all can never be in equilibrium.
        touched = np.zeros(n, bool)
        touched[np.asarray(ends).reshape(-1)] = True
        for i, f in self._loads:
            if not touched[i]:
                raise ModelError(f"load on {self._nodes[i]['name']!r}: the node has no element",
                                 self.source)
        for name, i, _ in spheres:   # nothing else would hold it against the strings
            if not fixed[i] and not touched[i]:
                raise ModelError(f"bone {name!r}: its centre node "
                                 f"{self._nodes[i]['name']!r} is free and has no element "
                                 "(fix it, or hold it by rods or bones)", self.source)
        for p in paths:
            p.setflags(write=False)
        ro = _readonly
        return Model(
            name=self.name,
            node_names=tuple(nd["name"] for nd in self._nodes),
            elements=tuple(order),
            positions=ro(np.array(pos, float)),
            fixed=ro(fixed),
            plane_point=ro(np.array(ppoint, float)),
            plane_normal=ro(np.array(pnormal, float)),
            contact=ro(contact),
            loads=ro(loads),
            ends=ro(np.array(ends, np.int32).reshape(-1, 2)),
            kind=ro(np.array(kind, np.int32)),
            stiffness=ro(np.array(stiff, float)),
            rest_length=ro(np.array(rest, float)),
            owner=ro(np.array(owner, np.int32)),
            law=law,
            law_params=law_params,
            paths=tuple(paths),
            bone_nodes=ro(np.array([e.nodes for e in bones] + [(i, i) for _, i, _ in spheres],
                                   np.int32).reshape(-1, 2)),
            bone_radius=ro(np.array([e.radius for e in bones] + [r for _, _, r in spheres],
                                    float)),
            bone_names=tuple(e.name for e in bones) + tuple(nm for nm, _, _ in spheres),
            bone_kind=ro(np.array([SHAPES[e.shape].kind for e in bones] + [SPHERE] * len(spheres),
                                  np.int32)),
            source=self.source,
            extras=dict(self.extras),
        )

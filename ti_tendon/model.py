"""Describing a tendon network: the builder and the immutable `Model`.

Units everywhere: millimetres (mm), newtons (N), megapascals (MPa = N/mm²).

A network is described with `ModelBuilder` (or a TOML file, see `ti_tendon.io`)
in terms a user thinks in — named nodes, strings, rods, bones and loads — and
`ModelBuilder.finalize()` turns that into a `Model`: flat, read-only numpy
arrays that the kernels consume.  Finalizing is where modelling choices land:

* A string with ``segments = n > 1`` becomes a chain of ``n`` internal
  elements joined by ``n - 1`` *particles* (extra free nodes) placed evenly on
  the straight line between its end nodes; each segment gets ``1/n`` of the
  string's rest length.  Particles let a string drape and slide over bones.
* A bone is a capsule (segment + radius) and also a stiff two-sided rod
  between its nodes (default E = 8000 MPa, area π r²).
* Every free node that belongs to a string (end node or particle) and is not an
  end of a bone is kept outside every bone capsule (frictionless, unilateral
  contact).  The capsule radius is the bone radius: a string's centreline stays
  at or outside it (the tendon's own thickness is ignored, as in the paper).
* Rest length defaults to the nodes' initial distance.

Internal elements are numbered strings first (segment by segment), then rods,
then bones.  *Named* elements (what users override in batched solves) are
numbered the same way: ``model.element_names`` lists them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError

from .physics import (BONE, KIND_NAMES, LAWS, ROD, STRING, TOE_SHAPE,  # noqa: F401
                      TOE_STRAIN)

BONE_MODULUS = 8000.0  # MPa, paper §II-C ("high stiffness of 8 GPa")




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


@dataclass(frozen=True)
class Element:
    """One named element as described: a string, rod or bone (lengths in mm)."""

    name: str
    kind: int                 # STRING, ROD or BONE
    nodes: tuple[int, int]    # user-node indices
    modulus: float            # MPa
    area: float               # mm²
    rest_length: float        # mm
    segments: int = 1
    radius: float = 0.0       # bone capsule radius, mm (0 for strings/rods)
    law: str = "linear"       # strings: "linear" or "toe" (ti_tendon.physics)
    toe_strain: float = 0.0   # toe law: strain where the toe region ends (0: linear law)
    toe_shape: float = TOE_SHAPE   # toe law: exponential shape factor


@dataclass(frozen=True)
class Model:
    """A finalized network: immutable description, no state.

    Node arrays cover all ``n_nodes`` nodes (user nodes first, then string
    particles); element arrays cover all ``n_internal`` internal elements.
    The derived arrays (incidence, step caps, flags) are computed from the
    description whenever a Model is made — by `ModelBuilder.finalize` and by
    every copy (`with_rest_lengths`) — and nothing is cached into a Model
    afterwards (MuJoCo's mjModel: the compiler derives, the solver reads).
    """

    name: str
    node_names: tuple[str, ...]          # user nodes only
    elements: tuple[Element, ...]        # named elements: strings, rods, bones
    positions: np.ndarray                # (N, 3) initial positions, mm
    fixed: np.ndarray                    # (N,) bool
    plane_point: np.ndarray              # (N, 3)
    plane_normal: np.ndarray             # (N, 3) unit, zero where the node is not plane-held
    contact: np.ndarray                  # (N,) bool: kept outside bones
    loads: np.ndarray                    # (N, 3) N
    ends: np.ndarray                     # (E, 2) int32 node indices of internal elements
    kind: np.ndarray                     # (E,) int32
    stiffness: np.ndarray                # (E,) E·A in N
    rest_length: np.ndarray              # (E,) mm
    owner: np.ndarray                    # (E,) int32 index into `elements`
    toe_strain: np.ndarray               # (E,) toe-law strain limit, 0 for the linear law
    toe_shape: np.ndarray                # (E,) toe-law shape factor
    paths: tuple[np.ndarray, ...]        # per named element: node indices from first to last node
    bone_nodes: np.ndarray               # (n_bones, 2) int32
    bone_radius: np.ndarray              # (n_bones,) mm
    bone_names: tuple[str, ...]
    source: str | None = None
    extras: dict = field(default_factory=dict, compare=False)   # e.g. [inference] sections
    # ---- derived in __post_init__ (never passed, never written later) -------
    incidence_ptr: np.ndarray = field(init=False, repr=False, compare=False)
    """(N + 1,) int32 CSR row pointers: node i's elements are incidence_element[ptr[i]:ptr[i+1]]."""
    incidence_element: np.ndarray = field(init=False, repr=False, compare=False)
    """(2E,) int32 element of each incidence (at least one entry: Taichi needs non-empty arrays)."""
    incidence_sign: np.ndarray = field(init=False, repr=False, compare=False)
    """(2E,) +1 where the node is the element's first end (the element pulls it towards the second)."""
    step_cap: np.ndarray = field(init=False, repr=False, compare=False)
    """(N,) mm: largest relaxation step of a node, a quarter of its shortest element
    (initial length or rest length, whichever is shorter)."""
    has_planes: bool = field(init=False, repr=False, compare=False)
    has_bones: bool = field(init=False, repr=False, compare=False)
    has_segmented: bool = field(init=False, repr=False, compare=False)
    """Whether any string has segments > 1 (particles)."""
    has_toe: bool = field(init=False, repr=False, compare=False)
    """Whether any string follows the toe law."""
    free_rank: np.ndarray = field(init=False, repr=False, compare=False)
    """(N,) int32 position of each free node in reverse Cuthill–McKee order over the
    elements (-1 for fixed nodes): the numbering that keeps Newton's stiffness banded."""
    free_band: int = field(init=False, repr=False, compare=False)
    """Largest rank difference between two free nodes joined by an element."""

    def __post_init__(self):
        n, ends = self.positions.shape[0], self.ends
        incident = [[] for _ in range(n)]
        for e, (a, b) in enumerate(ends):
            incident[a].append((e, 1.0))
            incident[b].append((e, -1.0))
        seg = np.linalg.norm(self.positions[ends[:, 1]] - self.positions[ends[:, 0]], axis=1)
        seg = np.minimum(seg, self.rest_length)
        cap = np.full(n, np.inf)
        np.minimum.at(cap, ends[:, 0], seg)
        np.minimum.at(cap, ends[:, 1], seg)
        cap[~np.isfinite(cap)] = 1.0
        derived = dict(
            incidence_ptr=np.cumsum([0] + [len(x) for x in incident]).astype(np.int32),
            incidence_element=np.array([e for x in incident for e, _ in x] or [0], np.int32),
            incidence_sign=np.array([s for x in incident for _, s in x] or [0.0]),
            step_cap=0.25 * cap)
        for k, v in derived.items():
            object.__setattr__(self, k, _readonly(v))
        rank, band = _banded_order(self.fixed, ends)
        object.__setattr__(self, "free_rank", _readonly(rank))
        object.__setattr__(self, "free_band", band)
        object.__setattr__(self, "has_planes", bool(np.any(self.plane_normal != 0)))
        object.__setattr__(self, "has_toe", bool(np.any(self.toe_strain > 0)))
        object.__setattr__(self, "has_bones", len(self.bone_names) > 0)
        object.__setattr__(self, "has_segmented",
                           any(e.kind == STRING and e.segments > 1 for e in self.elements))

    @property
    def n_nodes(self) -> int:
        return self.positions.shape[0]

    @property
    def n_user_nodes(self) -> int:
        return len(self.node_names)

    @property
    def n_internal(self) -> int:
        return self.ends.shape[0]

    @property
    def element_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.elements)

    @property
    def n_elements(self) -> int:
        return len(self.elements)

    def node_index(self, name: str) -> int:
        try:
            return self.node_names.index(name)
        except ValueError:
            raise KeyError(f"unknown node {name!r}") from None

    def element_index(self, name: str) -> int:
        for i, e in enumerate(self.elements):
            if e.name == name:
                return i
        raise KeyError(f"unknown element {name!r}")

    def named_rest_lengths(self) -> np.ndarray:
        """Rest length of each named element (mm), shape (n_elements,)."""
        return np.array([e.rest_length for e in self.elements])

    def internal_rest_lengths(self, named: np.ndarray) -> np.ndarray:
        """Map named rest lengths (..., n_elements) to internal ones (..., n_internal)."""
        named = np.asarray(named, dtype=float)
        if not self.has_segmented and self.n_internal == self.n_elements:
            return named.copy()          # one internal element per named one, same order
        seg = np.array([e.segments for e in self.elements], dtype=float)
        return (named / seg)[..., self.owner]

    def internal_stiffness(self, modulus: np.ndarray) -> np.ndarray:
        """Map named moduli (..., n_elements), MPa, to internal E·A (..., n_internal), N."""
        area = np.array([e.area for e in self.elements])
        ea = np.asarray(modulus, dtype=float) * area
        if not self.has_segmented and self.n_internal == self.n_elements:
            return ea
        return ea[..., self.owner]

    def with_rest_lengths(self, named) -> "Model":
        """A copy whose named elements have the given rest lengths (mm)."""
        named = np.asarray(named, dtype=float)
        elements = tuple(_replace(e, rest_length=float(l)) for e, l in zip(self.elements, named))
        rest = self.internal_rest_lengths(named)
        return _replace(self, elements=elements, rest_length=_readonly(rest))

    def with_tendon_law(self, law: str = "toe", strings=None, toe_strain: float = TOE_STRAIN,
                        toe_shape: float = TOE_SHAPE) -> "Model":
        """A copy whose strings (all, or those named in ``strings``) follow ``law``
        ('linear' or 'toe', see `ti_tendon.physics`); rods and bones keep theirs."""
        if law not in LAWS:
            raise ModelError(f"law must be one of {', '.join(map(repr, LAWS))}, got {law!r}")
        names = None if strings is None else set(strings)
        unknown = (names or set()) - {e.name for e in self.elements if e.kind == STRING}
        if unknown:
            raise ModelError(f"no string named {', '.join(sorted(map(repr, unknown)))}")
        elements = tuple(
            _replace(e, law=law, toe_strain=toe_strain if law == "toe" else 0.0,
                     toe_shape=toe_shape)
            if e.kind == STRING and (names is None or e.name in names) else e
            for e in self.elements)
        strain = np.array([elements[k].toe_strain for k in self.owner], float)
        shape = np.array([elements[k].toe_shape for k in self.owner], float)
        return _replace(self, elements=elements, toe_strain=_readonly(strain),
                        toe_shape=_readonly(shape))


def _banded_order(fixed: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, int]:
    """Free nodes numbered by reverse Cuthill–McKee (SciPy), and the bandwidth."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    free = np.nonzero(~fixed)[0]
    rank = np.full(fixed.shape[0], -1, np.int32)
    rank[free] = np.arange(free.size)
    a, b = rank[ends[:, 0]], rank[ends[:, 1]]
    both = (a >= 0) & (b >= 0)
    if both.any():
        graph = coo_matrix((np.ones(2 * both.sum()), (np.r_[a[both], b[both]],
                                                      np.r_[b[both], a[both]])),
                           shape=(free.size, free.size)).tocsr()
        order = reverse_cuthill_mckee(graph, symmetric_mode=True)
        new = np.empty(free.size, np.int32)
        new[order] = np.arange(free.size)
        rank[free] = new
        a, b = rank[ends[:, 0]], rank[ends[:, 1]]
    return rank, int(np.abs(a[both] - b[both]).max()) if both.any() else 0


def _replace(obj, **kw):
    import dataclasses
    return dataclasses.replace(obj, **kw)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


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
        if any(e.name == name for e in self._elements):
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
                   segments: int = 1, law: str = "linear", toe_strain=None,
                   toe_shape=None) -> int:
        """Tension-only elastic string from node ``a`` to ``b``.

        ``modulus`` MPa; ``radius`` mm or ``area`` mm²; ``rest_length`` mm
        (default: initial distance); ``segments`` > 1 lets it wrap over bones;
        ``law`` 'linear' or 'toe' (an exponential toe region up to the strain
        ``toe_strain``, default 0.03, shape ``toe_shape``, default 3, then linear
        with ``modulus``; see `ti_tendon.physics`).
        """
        where = self._where(f"string {name!r}")
        if not isinstance(law, str) or law not in LAWS:
            raise ModelError(f"law must be one of {', '.join(map(repr, LAWS))}, got {law!r}",
                             where)
        if law == "linear" and (toe_strain is not None or toe_shape is not None):
            raise ModelError("toe_strain and toe_shape go with law = 'toe'", where)
        k = self._add_element(STRING, name, a, b, modulus, radius, area, rest_length, segments)
        if law == "toe":
            e = self._elements[k]
            self._elements[k] = _replace(
                e, law="toe",
                toe_strain=TOE_STRAIN if toe_strain is None else _positive(
                    toe_strain, "toe_strain", where),
                toe_shape=TOE_SHAPE if toe_shape is None else _positive(
                    toe_shape, "toe_shape", where))
        return k

    def add_rod(self, name, a, b, modulus, radius=None, area=None, rest_length=None) -> int:
        """Two-sided elastic rod (tension and compression); fields as strings."""
        return self._add_element(ROD, name, a, b, modulus, radius, area, rest_length, 1)

    def add_bone(self, name, a, b, radius, modulus: float = BONE_MODULUS) -> int:
        """Bone: capsule of ``radius`` mm around segment a–b, and a stiff rod (area π r²)."""
        where = self._where(f"bone {name!r}")
        r = _positive(radius, "radius", where)
        return self._add_element(BONE, name, a, b, modulus, r, None, None, 1, capsule_radius=r)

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
        in_string = np.zeros(n_user, bool)
        bone_end = np.zeros(n_user, bool)
        order = ([e for e in self._elements if e.kind == STRING]
                 + [e for e in self._elements if e.kind == ROD]
                 + [e for e in self._elements if e.kind == BONE])
        ends, kind, stiff, rest, owner, paths = [], [], [], [], [], []
        toe_strain, toe_shape = [], []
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
            for s in range(len(path) - 1):
                ends.append((path[s], path[s + 1]))
                kind.append(e.kind)
                stiff.append(e.modulus * e.area)
                rest.append(e.rest_length / e.segments)
                owner.append(k)
                toe_strain.append(e.toe_strain)
                toe_shape.append(e.toe_shape)
            paths.append(np.asarray(path, dtype=np.int32))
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
        # A node with a load but no element at all can never be in equilibrium.
        touched = np.zeros(n, bool)
        touched[np.asarray(ends).reshape(-1)] = True
        for i, f in self._loads:
            if not touched[i]:
                raise ModelError(f"load on {self._nodes[i]['name']!r}: the node has no element",
                                 self.source)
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
            toe_strain=ro(np.array(toe_strain, float)),
            toe_shape=ro(np.array(toe_shape, float)),
            paths=tuple(paths),
            bone_nodes=ro(np.array([e.nodes for e in bones], np.int32).reshape(-1, 2)),
            bone_radius=ro(np.array([e.radius for e in bones], float)),
            bone_names=tuple(e.name for e in bones),
            source=self.source,
            extras=dict(self.extras),
        )

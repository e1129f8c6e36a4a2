"""Describing a tendon network: the immutable `Model` (its builder,
`ModelBuilder`, is in `ti_tendon.builder`).

Units everywhere: millimetres (mm), newtons (N), megapascals (MPa = N/mm²).

A network is described with `ModelBuilder` (or a TOML file, see `ti_tendon.io`)
in terms a user thinks in — named nodes, strings, rods, bones and loads — and
`ModelBuilder.finalize()` turns that into a `Model`: flat, read-only numpy
arrays that the kernels consume.  Finalizing is where modelling choices land:

* A string with ``segments = n > 1`` becomes a chain of ``n`` internal
  elements joined by ``n - 1`` *particles* (extra free nodes) placed evenly on
  the straight line between its end nodes; each segment gets ``1/n`` of the
  string's rest length.  Particles let a string drape and slide over bones.
* A bone is an obstacle of a kind (`ti_tendon.physics.SHAPES`, `bone_kind`):
  a capsule (segment + radius; the default) or an infinite cylinder (axis
  through its two nodes + radius), and then also a stiff two-sided rod between
  its nodes (default E = 8000 MPa, area π r²); or a sphere centred on one node
  (no rod, not an element: its row of `bone_nodes` names that node twice; the
  spheres come after the other bones).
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

import functools
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError

from .physics import (BONE, CAPSULE, KIND_NAMES, LAW_SLOTS, LAWS, ROD, SHAPE_NAMES,  # noqa: F401
                      SHAPES, SPHERE, STRING, TOE_SHAPE, TOE_STRAIN)

BONE_MODULUS = 8000.0  # MPa, paper §II-C ("high stiffness of 8 GPa")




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
    law: str = "linear"       # strings: a name in ti_tendon.physics.LAWS ("linear", "toe")
    law_params: tuple = ()    # the law's parameters in the order LAWS[law] names them
    shape: str = "capsule"    # bones: a name in ti_tendon.physics.SHAPES (not "sphere")

    @property
    def law_parameters(self) -> dict:
        """The law's parameters by name (e.g. {'toe_strain': 0.03, 'toe_shape': 3.0})."""
        return dict(zip(LAWS[self.law].names, self.law_params))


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
    law: np.ndarray                      # (E,) int32 law kind (ti_tendon.physics: LINEAR, TOE)
    law_params: np.ndarray               # (E, LAW_SLOTS) the law's parameters (physics.LAWS)
    paths: tuple[np.ndarray, ...]        # per named element: node indices from first to last node
    bone_nodes: np.ndarray               # (n_bones, 2) int32
    bone_radius: np.ndarray              # (n_bones,) mm
    bone_names: tuple[str, ...]
    source: str | None = None
    extras: dict = field(default_factory=dict, compare=False)   # e.g. [inference] sections
    bone_kind: np.ndarray | None = None  # (n_bones,) int32 physics.CAPSULE/SPHERE/CYLINDER
    # (None: all capsules)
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
    nonlinear_law: bool = field(init=False, repr=False, compare=False)
    """Whether any element follows a law other than the linear one (kernels drop
    the law dispatch otherwise)."""
    free_rank: np.ndarray = field(init=False, repr=False, compare=False)
    """(N,) int32 position of each free node in reverse Cuthill–McKee order over the
    elements (-1 for fixed nodes): the numbering that keeps Newton's stiffness banded."""
    free_band: int = field(init=False, repr=False, compare=False)
    """Largest rank difference between two free nodes joined by an element."""
    bone_joints: np.ndarray = field(init=False, repr=False, compare=False)
    """(P, 3) int32 rows (bone, bone, node): the capsule pairs that share a node
    (`bone_joints`), where a concave crease can hold an exact string."""

    def __post_init__(self):
        n, ends = self.positions.shape[0], self.ends
        ptr, elem, sign, rank, band = _structure(n, np.ascontiguousarray(ends, np.int64).tobytes(),
                                                 np.ascontiguousarray(self.fixed, bool).tobytes())
        seg = np.linalg.norm(self.positions[ends[:, 1]] - self.positions[ends[:, 0]], axis=1)
        seg = np.minimum(seg, self.rest_length)
        cap = np.full(n, np.inf)
        np.minimum.at(cap, ends[:, 0], seg)
        np.minimum.at(cap, ends[:, 1], seg)
        cap[~np.isfinite(cap)] = 1.0
        derived = dict(incidence_ptr=ptr, incidence_element=elem, incidence_sign=sign,
                       step_cap=_readonly(0.25 * cap), free_rank=rank, free_band=band)
        for k, v in derived.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "has_planes", bool(np.any(self.plane_normal != 0)))
        object.__setattr__(self, "nonlinear_law", bool(np.any(self.law != LAWS["linear"].kind)))
        object.__setattr__(self, "has_bones", len(self.bone_names) > 0)
        if self.bone_kind is None:
            object.__setattr__(self, "bone_kind",
                               _readonly(np.full(len(self.bone_names), CAPSULE, np.int32)))
        object.__setattr__(self, "has_segmented",
                           any(e.kind == STRING and e.segments > 1 for e in self.elements))
        object.__setattr__(self, "bone_joints",
                           _readonly(bone_joints(self.bone_nodes.reshape(-1, 2), self.bone_kind)))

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

    @property
    def bone_shapes(self) -> tuple[str, ...]:
        """Each bone's shape name (`ti_tendon.physics.SHAPES`), `bone_names` order."""
        return tuple(SHAPE_NAMES[int(k)] for k in self.bone_kind)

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
        return internal_rest(named, [e.segments for e in self.elements], self.owner)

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

    def with_tendon_law(self, law: str = "toe", strings=None, **params) -> "Model":
        """A copy whose strings (all, or those named in ``strings``) follow ``law``
        (a name in `ti_tendon.physics.LAWS`: 'linear', 'toe') with the law's
        parameters ``params`` by name (defaults: the law's; e.g. toe_strain=0.02);
        rods and bones keep theirs."""
        if law not in LAWS:
            raise ModelError(f"law must be one of {', '.join(map(repr, LAWS))}, got {law!r}")
        try:
            values = LAWS[law].values(params)
        except ValueError as exc:
            raise ModelError(f"law {law!r}: {exc}") from None
        names = None if strings is None else set(strings)
        unknown = (names or set()) - {e.name for e in self.elements if e.kind == STRING}
        if unknown:
            raise ModelError(f"no string named {', '.join(sorted(map(repr, unknown)))}")
        elements = tuple(
            _replace(e, law=law, law_params=values)
            if e.kind == STRING and (names is None or e.name in names) else e
            for e in self.elements)
        kinds, values = law_arrays(elements, self.owner)
        return _replace(self, elements=elements, law=kinds, law_params=values)


def law_arrays(elements, owner) -> tuple[np.ndarray, np.ndarray]:
    """(law (E,) int32, law_params (E, LAW_SLOTS)) of the internal elements
    (``owner``: each one's named element), read-only."""
    kinds = np.array([LAWS[elements[k].law].kind for k in owner], np.int32).reshape(-1)
    values = np.zeros((len(kinds), LAW_SLOTS))
    for i, k in enumerate(owner):
        p = elements[k].law_params
        values[i, :len(p)] = p
    return _readonly(kinds), _readonly(values)


def bone_joints(bone_nodes: np.ndarray, bone_kind: np.ndarray) -> np.ndarray:
    """(P, 3) int32 rows (bone, bone, node): every pair of capsules that share an
    end node — where a concave crease can hold a string
    (`ti_tendon.paths.crease_circles`); one row of -1 where there is none (Taichi
    needs non-empty arrays)."""
    caps = [i for i in range(len(bone_nodes)) if bone_kind[i] == CAPSULE]
    rows = [(i, j, int(n)) for i in caps for j in caps if j > i
            for n in set(bone_nodes[i].tolist()) & set(bone_nodes[j].tolist())]
    return np.array(rows or [(-1, -1, -1)], np.int32).reshape(-1, 3)


def internal_rest(named, segments, owner) -> np.ndarray:
    """Internal rest lengths (..., n_internal), mm: each named element's rest length
    (..., n_elements) split evenly over its ``segments``, for the internal
    elements whose ``owner`` it is — the one place a string's rest length is
    divided into segments (`ModelBuilder.finalize`, `Model.internal_rest_lengths`)."""
    return (np.asarray(named, float) / np.asarray(segments, float))[..., np.asarray(owner, int)]


@functools.lru_cache(maxsize=256)
def _structure(n: int, ends_bytes: bytes, fixed_bytes: bytes):
    """What a model's structure alone decides — the node-element incidence (CSR:
    pointers, elements in order, +1 where the node is the element's first end)
    and Newton's banded numbering — computed once per structure: every copy
    (`with_rest_lengths`, a study's loadings and postures) shares them, read
    only (Model.__post_init__ spent ~40 % of a robustness sample's Python
    building them again)."""
    ends = np.frombuffer(ends_bytes, np.int64).reshape(-1, 2)
    fixed = np.frombuffer(fixed_bytes, bool)
    incident = [[] for _ in range(n)]
    for e, (a, b) in enumerate(ends):
        incident[a].append((e, 1.0))
        incident[b].append((e, -1.0))
    ptr = np.cumsum([0] + [len(x) for x in incident]).astype(np.int32)
    elem = np.array([e for x in incident for e, _ in x] or [0], np.int32)
    sign = np.array([s for x in incident for _, s in x] or [0.0])
    rank, band = _banded_order(fixed, ends)
    return _readonly(ptr), _readonly(elem), _readonly(sign), _readonly(rank), band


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

"""The physics, written once (NumPy): element law, stiffness, capsule geometry, lever rule.

Units: mm, N, MPa (N/mm²).  Every function here is vectorised over leading
axes.  The Taichi kernels use ``ti.func`` twins of these functions
(`ti_tendon.kernels.physics`), each tested against its NumPy twin on random
inputs (tests/test_physics.py); the SciPy reference, the finger's draping, the
inference's tangent stiffness and the tests call this module.

Element law.  An element of axial stiffness ``k = E·A / L0`` (N/mm) between two
nodes at distance ``L`` carries the tension ``T = k (L − L0)``; a *string* is
tension-only (``T = 0`` when ``L ≤ L0``, slack), a *rod* or *bone* is
two-sided.  Its potential energy is ``½ k (L − L0)²`` while it carries load.
The stiffness of the element (the Hessian of its energy with respect to one
end node) is the material plus geometric term

    K = k n nᵀ + T/L (I − n nᵀ),      n = (x_b − x_a)/L,

(zero for a slack string).  Solvers modify it in two documented ways:
``slack_scale`` keeps a fraction of ``k n nᵀ`` on slack strings (the
relaxation keeps all of it, so its step never over-shoots a string that
tightens; Newton keeps a shrinking fraction, its continuation), and
``positive_geometric`` drops a negative geometric term (a rod in
compression) so a block stays positive semi-definite.

Tendon laws.  A string follows the *linear* law above or the *toe* law of
real tendon (`LAWS`): the stress–strain curve of tendon starts with a
compliant, exponential "toe" region while crimped collagen fibres straighten,
up to a strain of about 2–3 % (Butler, Grood, Noyes & Zernicke 1978, Exerc.
Sport Sci. Rev. 6:125; Maganaris & Paul 1999, J. Physiol. 521:307 in vivo), and
is linear beyond it.  We use the exponential toe of Thelen (2003, J. Biomech.
Eng. 125:70, shape factor k = 3), joined C¹ to the string's linear modulus at
the toe strain ε_t (default 3 %):

    T(ε) = EA ε_t (e^{kε/ε_t} − 1) / (k e^k)          0 < ε ≤ ε_t
    T(ε) = T(ε_t) + EA (ε − ε_t)                       ε > ε_t,
    T(ε_t) = EA ε_t (1 − e^{−k}) / k,                  ε = L/L0 − 1,

so dT/dε rises from EA e^{−k} (5 % of EA) to EA at ε_t and the toe law is the
more compliant one everywhere (T_toe(ε) < EA ε).  Both laws are monotone in
L, so a network of tension-only strings keeps a convex energy.

Laws are kinds.  Each element carries a law kind (`Model.law`) and
`LAW_SLOTS` parameters (`Model.law_params`, in the order its `Law` names
them); `LAWS` is the registry (name → `Law`) that the builder, the model file
and `Model.with_tendon_law` read, and `element_law` the one dispatch.  A new
law is an entry in `LAWS`, its function in `_LAW_FUNCTIONS` (T, dT/dL and the
energy from the strain), its branches in `ti_tendon.kernels.physics`
(`element_tension_and_stiffness`, `element_energy`) and a test against a
closed form.

Packed symmetric 3×3 blocks are stored as 6 numbers in the slot order
`SYM3_SLOTS` = (xx, yy, zz, xy, xz, yz).

Capsule.  A bone is the set of points within ``r`` of the segment a–b.  The
closest point of the axis to p is ``a + t (b − a)`` with
``t = clamp((p − a)·(b − a)/|b − a|², 0, 1)``.  A force ``f`` applied to the
axis at parameter ``t`` goes to the bone's end nodes by the lever rule:
``(1 − t) f`` to a and ``t f`` to b (same resultant and moment about the axis
point).

Obstacle kinds (issue 19).  Every obstacle ("bone") is the set of points
within ``r`` of the axis points ``a + t (b − a)`` for t in its `Shape`'s
``span``: a *capsule* t ∈ [0, 1]; a *sphere* t ∈ [0, 0], centred on one node
(its two node indices are equal, b = a: no rod); a *cylinder* t ∈ (−∞, ∞),
the infinite cylinder about the line through its two nodes, as MuJoCo's
cylinder wrap treats it (the helix is the exact geodesic: no caps, no rims;
drawn between its nodes).  `bone_parameter` is the one dispatch of the
geometry: the closest axis parameter, clamped to the span (unclamped for a
cylinder; 0 for a zero axis, no 0/0).  The wrap dispatch is
`ti_tendon.wrapping.bone_axis`: each kind is wrapped by the one capsule wrap
with a capsule standing for it (a sphere: a capsule of zero axis; a
cylinder: a capsule whose axis reaches past the segment's ends, so its rims
are never met).  A capsule's arithmetic is the original one, bit for bit.
`SHAPES` is the registry (name → `Shape`) that the builder and the model
file read; `Model.bone_kind` holds each bone's kind.  A new shape: its entry
here and its branch in `bone_parameter` (physics.py), its branch in
`bone_axis` (wrapping.py), their ``ti.func`` twins
(kernels/physics.py: `bone_parameter`, `bone_axis`) and a closed-form test;
the drawing (finger/draw.py, recording.py) falls back to its axis' capsule.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# element kinds (Model.kind)
STRING, ROD, BONE = 0, 1, 2
KIND_NAMES = {STRING: "string", ROD: "rod", BONE: "bone"}

# tendon laws (per element): kinds, parameter slots; toe defaults: Thelen 2003
# shape, toe up to 3 % strain
LINEAR, TOE = 0, 1
LAW_SLOTS = 2
TOE_STRAIN = 0.03
TOE_SHAPE = 3.0


@dataclass(frozen=True)
class Law:
    """A tendon law: its kind (`Model.law`) and its parameters, ((name,
    default), ...) in slot order (`Model.law_params`; every one positive)."""

    kind: int
    params: tuple = ()

    @property
    def names(self) -> tuple:
        return tuple(name for name, _ in self.params)

    def values(self, given: dict | None = None) -> tuple:
        """The law's parameter values in slot order: ``given`` (name → value)
        over the defaults.  ValueError for an unknown name or a value that is
        not a positive number."""
        given = dict(given or {})
        unknown = sorted(set(given) - set(self.names))
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)} for this law"
                             + (f" (it takes {', '.join(self.names)})" if self.names
                                else " (it takes none)"))
        out = []
        for name, default in self.params:
            v = given.get(name, default)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) \
                    or v <= 0:
                raise ValueError(f"{name} must be a positive number, got {v!r}")
            out.append(float(v))
        return tuple(out)


LAWS = {"linear": Law(LINEAR),
        "toe": Law(TOE, (("toe_strain", TOE_STRAIN), ("toe_shape", TOE_SHAPE)))}

# obstacle kinds (Model.bone_kind): see the module docstring
CAPSULE, SPHERE, CYLINDER = 0, 1, 2


@dataclass(frozen=True)
class Shape:
    """An obstacle kind: its code (`Model.bone_kind`), how many nodes it names
    (2: an axis a–b and a stiff rod between them; 1: centred on one node, no
    rod) and its span of axis parameters (t_lo, t_hi)."""

    kind: int
    nodes: int
    span: tuple


SHAPES = {"capsule": Shape(CAPSULE, 2, (0.0, 1.0)),
          "sphere": Shape(SPHERE, 1, (0.0, 0.0)),
          "cylinder": Shape(CYLINDER, 2, (-np.inf, np.inf))}
SHAPE_NAMES = {s.kind: name for name, s in SHAPES.items()}

# packed symmetric 3×3 slots
XX, YY, ZZ, XY, XZ, YZ = range(6)
SYM3_SLOTS = ("xx", "yy", "zz", "xy", "xz", "yz")


def tension_only(kind) -> np.ndarray:
    """True where the element kind is a tension-only string."""
    return np.asarray(kind) == STRING


def _toe_law(strain, ea, rest_length, params):
    """The toe law (module docstring): (T, dT/dL, energy) from the strain, with
    ``params`` = (toe strain ε_t, shape k)."""
    et, k = params[..., 0], params[..., 1]
    inside = np.minimum(np.maximum(strain, 0.0), et)
    t = ea * et * np.expm1(k * inside / et) / (k * np.exp(k))
    dt = ea * np.exp(k * (inside / et - 1.0)) / rest_length
    t_et = ea * et * -np.expm1(-k) / k
    over = np.maximum(strain - et, 0.0)
    w = rest_length * (ea * et / (k * np.exp(k)) * (et / k * np.expm1(k * inside / et) - inside)
                       + t_et * over + 0.5 * ea * over ** 2)
    beyond = strain > et
    return (np.where(beyond, t_et + ea * (strain - et), t),
            np.where(beyond, ea / rest_length, dt), w)


# kind → (strain, EA, L0, params (…, LAW_SLOTS)) → (T, dT/dL, energy); the
# linear law is element_law's start
_LAW_FUNCTIONS = {TOE: _toe_law}


def element_law(length, rest_length, ea, is_string, law=LINEAR, law_params=None):
    """(T, dT/dL, energy) of each element: the tension (N; zero for a slack
    string, negative = compression), the axial tangent stiffness (N/mm; EA/L0
    for the linear law, also when slack: the material stiffness a solver may
    keep, see `element_stiffness`) and the strain energy ∫ T dL (N·mm) of an
    element of length L (mm), rest length L0 (mm), E·A (N) following law kind
    ``law`` with parameters ``law_params`` (…, `LAW_SLOTS`) (module docstring)."""
    length, rest_length, ea = (np.asarray(a, float) for a in (length, rest_length, ea))
    law = np.asarray(law)
    stretch = length - rest_length
    strain = length / rest_length - 1.0
    t = ea * strain
    dt = ea / rest_length + 0.0 * strain
    w = 0.5 * ea / rest_length * stretch ** 2
    for kind, fn in _LAW_FUNCTIONS.items():
        mine = law == kind
        if np.any(mine):
            p = np.broadcast_to(np.asarray(law_params, float),
                                np.shape(mine) + (LAW_SLOTS,))
            p = np.where(mine[..., None], p, 1.0)          # (no 0/0 where unused)
            kt, kdt, kw = fn(strain, ea, rest_length, p)
            t, dt, w = np.where(mine, kt, t), np.where(mine, kdt, dt), np.where(mine, kw, w)
    slack = np.asarray(is_string) & (stretch <= 0.0)
    return np.where(slack | (np.asarray(is_string) & (t <= 0.0)), 0.0, t), dt, \
        np.where(slack, 0.0, w)


def element_tension(length, rest_length, ea, is_string, law=LINEAR,
                    law_params=None) -> np.ndarray:
    """Axial force T (N) of each element (`element_law`)."""
    return element_law(length, rest_length, ea, is_string, law, law_params)[0]


def element_tension_and_stiffness(length, rest_length, ea, is_string, law=LINEAR,
                                  law_params=None):
    """(T, dT/dL) of each element (`element_law`)."""
    return element_law(length, rest_length, ea, is_string, law, law_params)[:2]


def element_energy(length, rest_length, ea, is_string, law=LINEAR,
                   law_params=None) -> np.ndarray:
    """Strain energy ∫ T dL (N·mm) of each element: ½ k (L − L0)² for the
    linear law; 0 for a slack string (`element_law`)."""
    return element_law(length, rest_length, ea, is_string, law, law_params)[2]


def element_stiffness(direction, length, tension, k_axial, is_slack=False,
                      slack_scale: float = 0.0, positive_geometric: bool = False) -> np.ndarray:
    """Stiffness blocks (..., 3, 3), N/mm: ``k' n nᵀ + T/L (I − n nᵀ)``.

    ``direction`` (..., 3) unit vectors a→b, ``length`` (...) mm, ``tension``
    (...) N, ``k_axial`` (...) = EA/L0 in N/mm.  ``k' = k`` for a loaded
    element and ``slack_scale · k`` for a slack string (``is_slack``);
    ``positive_geometric`` uses max(T, 0) in the geometric term.
    """
    n = np.asarray(direction, float)
    t = np.asarray(tension, float)
    if positive_geometric:
        t = np.maximum(t, 0.0)
    k = np.where(is_slack, slack_scale, 1.0) * np.asarray(k_axial, float)
    nn = n[..., :, None] * n[..., None, :]
    kg = (t / np.asarray(length, float))[..., None, None]
    return k[..., None, None] * nn + kg * (np.eye(3) - nn)


def pack_sym3(m) -> np.ndarray:
    """(..., 3, 3) symmetric → (..., 6) in `SYM3_SLOTS` order."""
    m = np.asarray(m)
    return np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2],
                     m[..., 0, 1], m[..., 0, 2], m[..., 1, 2]], axis=-1)


def unpack_sym3(p) -> np.ndarray:
    """(..., 6) in `SYM3_SLOTS` order → (..., 3, 3) symmetric."""
    p = np.asarray(p)
    rows = [[p[..., XX], p[..., XY], p[..., XZ]],
            [p[..., XY], p[..., YY], p[..., YZ]],
            [p[..., XZ], p[..., YZ], p[..., ZZ]]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def cross3(a, b) -> np.ndarray:
    """a × b of two 3-vectors: `np.cross`'s own products, without its axis
    handling — ~50 µs a call there, 2.7 s of the sensitivity study's path
    sampling (`ti_tendon.wrapping`, 47,000 calls; cProfile)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def norm3(v) -> float:
    """|v| of one small vector: `np.linalg.norm`'s own √(v·v), bit for bit,
    without its argument handling (~3 of its ~4 µs a call; the sampled wraps
    of `ti_tendon.wrapping` call it ~30,000 times a sensitivity study)."""
    return math.sqrt(float(v @ v))


def capsule_parameter(p, a, b) -> np.ndarray:
    """Parameter t ∈ [0, 1] of the point of segment a–b closest to p (…, 3)."""
    p, a, b = map(np.asarray, (p, a, b))
    ab = b - a
    return np.clip(np.sum((p - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)


def bone_parameter(p, a, b, kind=CAPSULE) -> np.ndarray:
    """Parameter t of the axis point a + t (b − a) of an obstacle of ``kind``
    closest to p: clamped to [0, 1] (capsule, and a sphere, whose zero axis
    gives t = 0 with no 0/0), unclamped for a cylinder (module docstring)."""
    p, a, b = map(np.asarray, (p, a, b))
    ab = b - a
    t = np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    return np.where(np.asarray(kind) == CYLINDER, t, np.clip(t, 0.0, 1.0))


def bone_closest_point(p, a, b, kind=CAPSULE):
    """(q, t): the axis point q of an obstacle of ``kind`` closest to p, and its
    parameter t (`bone_parameter`)."""
    t = bone_parameter(p, a, b, kind)
    a, b = np.asarray(a), np.asarray(b)
    return a + t[..., None] * (b - a), t


def bone_surface_point(p, a, b, radius, kind=CAPSULE):
    """`capsule_surface_point` for an obstacle of ``kind`` (module docstring)."""
    q, _ = bone_closest_point(p, a, b, kind)
    return _surface_from_axis(p, q, radius)


def capsule_closest_point(p, a, b):
    """(q, t): the point q of the axis a–b closest to p, and its parameter t."""
    t = capsule_parameter(p, a, b)
    a, b = np.asarray(a), np.asarray(b)
    return a + t[..., None] * (b - a), t


def capsule_surface_point(p, a, b, radius):
    """(s, n, dist): the point s of the capsule surface closest to p, the outward
    unit normal n there, and p's distance from the axis (mm).  A point on the
    axis has no normal (n = 0, s = p)."""
    q, _ = capsule_closest_point(p, a, b)
    return _surface_from_axis(p, q, radius)


def _surface_from_axis(p, q, radius):
    """(s, n, dist) of p about its closest axis point q (`capsule_surface_point`)."""
    d = np.asarray(p) - q
    dist = np.linalg.norm(d, axis=-1)
    safe = dist > 1e-12 * np.asarray(radius)
    n = np.where(safe[..., None], d / np.where(safe, dist, 1.0)[..., None], 0.0)
    s = np.where(safe[..., None], q + n * np.asarray(radius)[..., None], p)
    return s, n, dist


def lever_rule(force, t):
    """Shares ``((1 − t) f, t f)`` of a force f applied to a bone's axis at
    parameter t, for its first and second end node."""
    force, t = np.asarray(force), np.asarray(t)[..., None]
    return (1.0 - t) * force, t * force

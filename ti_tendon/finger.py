"""A generic 3-D index finger and Winslow's rhombus draped over it (paper §II-C,
Figs. 3 and 4), with the study's variants (issue 11).

Frame (mm): the MCP joint centre is the origin, **x** points distally along the
metacarpal, **z** dorsally and **y** radially (towards the thumb); x × y = z.
The finger's midline (sagittal) plane is y = 0.  Flexion at a joint rotates
every bone distal of it about an axis parallel to **y** through the joint
centre, carrying the distal bone towards −z (palmar).  Ad-abduction is neutral
(the paper's two postures); only flexion angles are taken.

Bones: capsules of radius 10, 8, 6 and 4 mm (paper §II-C) between the joint
nodes CMC–MCP–PIP–DIP–TIP, all fixed (they set the posture).  Segment lengths
are the generic index-finger lengths of An, Chao, Cooney & Linscheid, "Normative
model of human hand for biomechanical analysis", J. Biomech. 12:775–788
(1979), as tabulated for the index finger by Buchner, Hines & Hemami, "A
dynamic model for finger interphalangeal coordination", J. Biomech.
21:459–468 (1988): metacarpal 68.1 mm, proximal phalanx 39.8 mm, middle
22.4 mm, distal 15.8 mm.  These are the values commonly quoted from those
tables (not re-checked here against the printed tables; change
`SEGMENT_LENGTH` if yours differ); the results depend on them through the
geometry of the wraps.  Every number of the geometry lives in a `Geometry`
(defaults: the constants below), so the robustness study can sample fingers.

The network (see ``docs/winslow_network.png``, drawn by `draw_network`), per
side s ∈ {r (radial, +y), u (ulnar, −y)}; user nodes

  EE_in, DI_in, PI_in   input nodes (free, loaded): the extrinsic extensor on
                        the dorsal midline of the metacarpal, the dorsal (radial)
                        and palmar (ulnar) interosseous beside the metacarpal
                        head (see "Input nodes" below);
  C1, C2                proximal and distal nodes of the central band, on the
                        dorsum of the proximal phalanx, held to the midline
                        plane y = 0 (the paper's "white" nodes);
  I_s                   interosseous junction, side of the proximal phalanx, at
                        the level of C1;
  L_s                   lateral-band junction, side of the proximal phalanx, at
                        the level of C2;
  T                     where the two lateral bands converge, dorsum of the
                        middle phalanx (free, not plane-held);
  PS, TS                insertions (fixed): proximal slip on the dorsal base of
                        the middle phalanx, terminal slip on the dorsal base of
                        the distal phalanx, just distal of the joint's
                        bulge (a point of the shaft surface outside the
                        neighbouring capsule);

and strings (all E = 1000 MPa, radius 0.5 mm, segmented so they wrap)

  EE               EE_in → C1     extrinsic extensor tendon
  DI, PI           DI_in → I_r, PI_in → I_u   interosseous tendons
  central_band     C1 → C2
  proximal_slip    C2 → PS        (output 1; the central slip)
  lateral_slip_s   I_s → L_s      interosseous fibres joining the lateral band
  lateral_band_s   L_s → T
  terminal_slip    T → TS         (output 2)
  offshoot_s       C1 → L_s       lateral offshoot of the extensor (cross string)
  diagonal_s       I_s → C2       diagonal band of the interosseous (cross string)
  transverse_s     optional transverse band (Garcia-Elias), by `Variant.band`:
                   ``c2_l``: C2 → L_s, "connecting the central band to each
                   lateral band" as the paper says; ``c1_i``: C1 → I_s, a
                   second interosseous-to-central path beside the diagonal
                   band (the study's first version, kept as a variant).

The offshoot and the diagonal band of a side cross each other (they pass
without touching).

C1 and I_s sit at 37 % of the proximal phalanx (schematic layout).  That
was chosen when the solver kept one contact normal per node, so that no
junction was pulled into the concave crease where the metacarpal's r = 10 mm
end sphere meets the r = 8 mm proximal phalanx (the phalanx's surface leaves
the sphere 6 mm from the MCP, 15 % of its length): with C1 and I_s at 25 % the
flexed/with-transverse/proximal/full case stalled at a 6 N residual.  The
crease contact (issue 10) removed that limit — junctions at 12–25 % converge —
and the anatomical layout below puts C1 at 15 % and I_s at 25 %, where
Zancolli puts them; the schematic layout keeps 37 % so that the default
variant stays the network the study's first results were computed on.  The
*insertion* of the cross strings (on the lateral band at L_s and on the
central band at C2) is ``proximal`` (55 % of the proximal phalanx) or
``distal`` (80 %); that moves nodes, not connections, so every posture and
insertion of one topology shares one structure and is solved in one batch.

The anatomical layout (`ANATOMICAL`, variant ``anatomical``) places the nodes
where Zancolli's description of the extensor mechanism puts them (Zancolli,
"Structural and Dynamic Bases of Hand Surgery", 2nd ed., Lippincott 1979,
ch. 1; the numbers are our reading of the description, not measurements):

  C1 at 15 % of the proximal phalanx — "the extensor tendon divides at the base
     of the proximal phalanx into a central slip and two lateral slips"; 15 %
     (6 mm) is where the phalanx leaves the metacarpal head's capsule, i.e.
     the crease;
  I_s at 25 %, 75° — the interosseous tendon joins the hood over the proximal
     third of the phalanx and continues as the lateral band on the
     dorsolateral side (Zancolli; the study's original 25 %);
  L_s at 75 % (proximal) or 88 % (distal), 75° — "the lateral slips join the
     lateral bands at a shallow angle near the PIP"; the two values bracket
     "near";
  C2 at the same 75 % / 88 % — "the diagonal fibres reach the central slip just
     proximal to the PIP";
  T at 60 % of the middle phalanx, as in the schematic layout (the lateral
     bands converge over the distal half of the middle phalanx, held by the
     triangular ligament).

C1 sits where the crease begins, so this layout needs the crease contact of
issue 10 in general.  With today's solver all 24 cases of the drawn finger
converge, and the variant converged on 15 of 16 sampled fingers (the 16th
stalls at the MCP crease); the study reports ``all_converged`` as found.

Rest lengths (`Variant.rest`):

* ``draped`` — each string's draped length in the posture being built: the
  network is drawn just taut on the bones of that posture (the straight line
  between its end nodes, each particle pushed radially out of the bones exactly
  as the solver's start does), so the equilibrium comes from the loads alone.
* ``tone`` — form-finding (`form_find`): the paper's networks always carry "at
  least a 10-N tension at each input tendon simulating muscle tone"; we choose
  rest lengths so that the drawn network *is* the equilibrium under that tone.
  Unknowns: one tension T ≥ 0 per string (a frictionless wrap carries one
  tension, so each string pulls its end nodes along its first and last segment
  with the same T), a contact force ≥ 0 along the outward normal at every free
  user node that lies on a bone, and a free reaction along the plane normal at
  C1 and C2.  Equations: force balance of every free user node under the tone
  (particles are not balanced individually: they slide along the bone; but
  relaxing them shortens the drawn chords over the bones by 0.1–0.5 mm, as
  much as the tone stretches a string, 10 N / 785 N ≈ 1.3 % — one more reason
  for the settling step below).  We solve the bounded least squares problem
  ``min |A x + b|² + μ |T|²`` (SciPy's ``lsq_linear``, BVLS, μ = 1e-9, a
  weight on Σ T² against the squared residual): where balance is possible it
  is met to ~1e-8 N, and among the tensions that balance the tone (a set with
  more than one member only where the unknowns outnumber the equations, here
  with the C1 → I band in flexion) it picks the least-norm one (smallest
  Σ T²).  The
  largest unbalanced force left is reported (`form_find`'s ``residual``).  Then
  L0 = L / (1 + T / EA) per string, L its drawn path length, EA = E·π r².
  The schematic drawing is *not* an equilibrium under the tone for any T ≥ 0:
  counted per symmetric half, the free junctions give as many balance
  equations as there are tensions and contact forces, and the exact solution
  needs negative tensions, so 0.03–4 N stay unbalanced (only the C1 → I band
  in flexion adds enough unknowns).  So the form-finding ends with one batched
  relaxation under the tone alone (`_form_found`): the junctions settle by
  0.4–10 mm (``extras["_form"]["settle_move"]``), and that settled network,
  with the rest lengths above, is the variant's drawn network — an exact
  equilibrium under the tone, and the start of every loaded case.
* ``reference`` — tendons do not change length with posture: the ``tone``
  rest lengths of the extended posture (same layout, band and insertion) are
  kept in every posture; in flexion the network then finds its own
  equilibrium away from its drawing.

Input nodes.  A muscle pulls along its line of action, so at an equilibrium
the free input node lies on that line through the point where its tendon
leaves the network.  With ``draped`` rest lengths (the first version) DI_in and
PI_in sit on the sides of the metacarpal head (85 %, 100° from dorsal) and
swing onto their line under load.  For ``tone`` and ``reference`` (form-found)
networks they are drawn where the tone holds them: on the line of action
through I_s, `INPUT_TENDON_LENGTH` mm from it, so the drawing can be an
equilibrium.  EE_in stays on the dorsal metacarpal (its line, −x, is tangent
to the bone there).

Loads: EE pulls along −x (the metacarpal axis); DI and PI pull proximally and
somewhat palmarly and outwards, along their muscles' line of action beside the
metacarpal (`INTEROSSEOUS_LINE`), fixed in the metacarpal frame for every
posture.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .model import STRING, Model, ModelBuilder

# --- geometry --------------------------------------------------------------
BONES = ("metacarpal", "proximal", "middle", "distal")
JOINTS = ("CMC", "MCP", "PIP", "DIP", "TIP")
SEGMENT_LENGTH = {"metacarpal": 68.1, "proximal": 39.8, "middle": 22.4, "distal": 15.8}  # mm
BONE_RADIUS = {"metacarpal": 10.0, "proximal": 8.0, "middle": 6.0, "distal": 4.0}      # mm
TENDON_MODULUS = 1000.0   # MPa (1 GPa, paper §II-C)
TENDON_RADIUS = 0.5       # mm

POSTURES = {"extended": (10.0, 10.0, 10.0), "flexed": (45.0, 45.0, 10.0)}  # MCP, PIP, DIP °
LOADINGS = {"extensor": (100.0, 10.0, 10.0),          # EE, DI, PI tensions, N
            "interosseous": (10.0, 100.0, 100.0),
            "full": (100.0, 100.0, 100.0)}
TONE = (10.0, 10.0, 10.0)   # N at EE, DI, PI: the paper's muscle tone (§II-C)
TOPOLOGIES = ("without_transverse", "with_transverse")
INSERTIONS = ("proximal", "distal")
MIDLINE = ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))   # plane (point, normal): y = 0

# Line of action of the radial (DI) input in the metacarpal frame: proximal,
# palmar and slightly outward; the ulnar (PI) one is its mirror image (y → −y).
INTEROSSEOUS_LINE = (-1.0, 0.15, -0.25)
EXTENSOR_LINE = (-1.0, 0.0, 0.0)
INPUT_TENDON_LENGTH = 20.0   # mm from I_s to DI_in/PI_in when drawn on the line of action

# Where the user nodes sit: (bone, fraction of the bone's length from its
# proximal joint, angle from dorsal towards radial in degrees).  Side nodes are
# given for the radial side; the ulnar ones mirror them.
INSERTION_FRACTION = {"proximal": 0.55, "distal": 0.80}   # C2 and L_s on the proximal phalanx
LAYOUT = {
    "EE_in": ("metacarpal", 0.60, 0.0),
    "DI_in": ("metacarpal", 0.85, 100.0),
    "C1": ("proximal", 0.37, 0.0),
    "I": ("proximal", 0.37, 75.0),
    "C2": ("proximal", None, 0.0),      # INSERTION_FRACTION
    "L": ("proximal", None, 75.0),      # INSERTION_FRACTION
    "T": ("middle", 0.60, 0.0),
}
PS_OFFSET = 6.0   # mm distal of the PIP along the middle phalanx (outside the r=8 bulge)
TS_OFFSET = 5.0   # mm distal of the DIP along the distal phalanx (outside the r=6 bulge)

# Segments per string: fixed per string (one structure for every posture and
# insertion), about 1.5–2.5 mm each where the string wraps.
SEGMENTS = {"EE": 16, "DI": 8, "PI": 8, "central_band": 8, "proximal_slip": 12,
            "lateral_slip": 8, "lateral_band": 14, "terminal_slip": 8, "offshoot": 10,
            "diagonal": 10, "transverse": 6}

SIDES = ("r", "u")   # radial (+y), ulnar (−y)


@dataclass(frozen=True)
class Geometry:
    """Every number that places the finger and its network (mm, degrees).

    ``layout`` maps a node to (bone, fraction of the bone from its proximal
    joint or None for the insertion level, angle from dorsal towards radial);
    ``insertion_fraction`` gives the level of C2 and L_s for each insertion;
    ``interosseous_line`` is the DI line of action (PI mirrors it)."""

    segment_length: dict = field(default_factory=lambda: dict(SEGMENT_LENGTH))
    bone_radius: dict = field(default_factory=lambda: dict(BONE_RADIUS))
    layout: dict = field(default_factory=lambda: dict(LAYOUT))
    insertion_fraction: dict = field(default_factory=lambda: dict(INSERTION_FRACTION))
    ps_offset: float = PS_OFFSET
    ts_offset: float = TS_OFFSET
    interosseous_line: tuple = INTEROSSEOUS_LINE
    input_tendon_length: float = INPUT_TENDON_LENGTH

    def to_dict(self) -> dict:
        """JSON-ready copy."""
        return {"segment_length": dict(self.segment_length),
                "bone_radius": dict(self.bone_radius),
                "layout": {k: list(v) for k, v in self.layout.items()},
                "insertion_fraction": dict(self.insertion_fraction),
                "ps_offset": self.ps_offset, "ts_offset": self.ts_offset,
                "interosseous_line": list(self.interosseous_line),
                "input_tendon_length": self.input_tendon_length}


SCHEMATIC = Geometry()
# Zancolli (1979), read as described in the module docstring.
ANATOMICAL = Geometry(
    layout={"EE_in": ("metacarpal", 0.60, 0.0), "DI_in": ("metacarpal", 0.85, 100.0),
            "C1": ("proximal", 0.15, 0.0), "I": ("proximal", 0.25, 75.0),
            "C2": ("proximal", None, 0.0), "L": ("proximal", None, 75.0),
            "T": ("middle", 0.60, 0.0)},
    insertion_fraction={"proximal": 0.75, "distal": 0.88})
LAYOUTS = {"schematic": SCHEMATIC, "anatomical": ANATOMICAL}


@dataclass(frozen=True)
class Variant:
    """One version of the study's modelling choices (see the module docstring):
    ``band`` 'c2_l' or 'c1_i' (where the transverse band runs), ``rest``
    'draped', 'tone' or 'reference' (how rest lengths are set), ``layout``
    'schematic' or 'anatomical' (where the nodes sit)."""

    band: str
    rest: str
    layout: str
    description: str

    @property
    def inputs_on_line(self) -> bool:
        """Input nodes drawn on their line of action (form-found networks)."""
        return self.rest != "draped"


BANDS = ("c2_l", "c1_i")
REST_RULES = ("draped", "tone", "reference")
REFERENCE_POSTURE = "extended"
VARIANTS = {
    "transverse_c2_l": Variant(
        "c2_l", "tone", "schematic",
        "the paper's band (central band C2 to each lateral band L), rest lengths "
        "form-found under the 10 N tone in each posture"),
    "transverse_c1_i": Variant(
        "c1_i", "draped", "schematic",
        "the first version: band C1 to the interosseous junction I, rest lengths "
        "draped just taut in each posture"),
    "rest_tone": Variant(
        "c1_i", "tone", "schematic",
        "band C1 to I as in transverse_c1_i, rest lengths form-found under the "
        "10 N tone in each posture"),
    "rest_reference_posture": Variant(
        "c2_l", "reference", "schematic",
        "as transverse_c2_l, but the extended posture's form-found rest lengths "
        "are kept in flexion"),
    "anatomical": Variant(
        "c2_l", "tone", "anatomical",
        "as transverse_c2_l on Zancolli's layout (split at the base of the "
        "proximal phalanx, junctions near the PIP)"),
}
# The paper states both choices of this variant (the band's ends, and the 10 N
# tone that every network carries); see docs/sensitivity.md.
DEFAULT_VARIANT = "transverse_c2_l"


def get_variant(v) -> Variant:
    """A `Variant` from its name in `VARIANTS` (or a `Variant`)."""
    if isinstance(v, Variant):
        return v
    try:
        return VARIANTS[v]
    except KeyError:
        raise ValueError(f"unknown variant {v!r}; choose one of {', '.join(VARIANTS)}") from None


def _rot_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def posture_angles(posture) -> tuple[float, float, float]:
    """(MCP, PIP, DIP) flexion in degrees from a posture name or three angles."""
    if isinstance(posture, str):
        try:
            return POSTURES[posture]
        except KeyError:
            raise ValueError(f"unknown posture {posture!r}; choose one of "
                             f"{', '.join(POSTURES)} or give (MCP, PIP, DIP) angles") from None
    angles = tuple(float(a) for a in posture)
    if len(angles) != 3 or not all(math.isfinite(a) for a in angles):
        raise ValueError(f"a posture is three finite flexion angles (MCP, PIP, DIP), got {posture!r}")
    return angles


@dataclass(frozen=True)
class Finger:
    """Joint centres and bone frames of the finger in one posture (mm)."""

    angles: tuple[float, float, float]      # MCP, PIP, DIP flexion, degrees
    joints: dict                            # joint name -> (3,) position
    axis: dict                              # bone name -> unit vector, proximal → distal
    dorsal: dict                            # bone name -> unit dorsal normal
    radius: dict = field(default_factory=lambda: dict(BONE_RADIUS))   # bone -> mm

    def surface(self, bone: str, s: float, phi: float, lift: float = 0.0) -> np.ndarray:
        """Point ``s`` mm from the bone's proximal joint along its axis, on its
        surface (plus ``lift`` mm) at angle ``phi`` degrees from dorsal towards
        radial (+y)."""
        base = self.joints[JOINTS[BONES.index(bone)]]
        a = math.radians(phi)
        out = math.cos(a) * self.dorsal[bone] + math.sin(a) * np.array([0.0, 1.0, 0.0])
        return base + s * self.axis[bone] + (self.radius[bone] + lift) * out


def finger(posture="extended", geometry: Geometry | None = None) -> Finger:
    """The finger in a posture (a name from `POSTURES` or (MCP, PIP, DIP) degrees)."""
    g = SCHEMATIC if geometry is None else geometry
    mcp, pip, dip = posture_angles(posture)
    total = {"metacarpal": 0.0, "proximal": mcp, "middle": mcp + pip, "distal": mcp + pip + dip}
    axis = {b: _rot_y(total[b]) @ np.array([1.0, 0.0, 0.0]) for b in BONES}
    dorsal = {b: _rot_y(total[b]) @ np.array([0.0, 0.0, 1.0]) for b in BONES}
    joints = {"MCP": np.zeros(3)}
    joints["CMC"] = -g.segment_length["metacarpal"] * axis["metacarpal"]
    joints["PIP"] = joints["MCP"] + g.segment_length["proximal"] * axis["proximal"]
    joints["DIP"] = joints["PIP"] + g.segment_length["middle"] * axis["middle"]
    joints["TIP"] = joints["DIP"] + g.segment_length["distal"] * axis["distal"]
    return Finger((mcp, pip, dip), joints, axis, dorsal, dict(g.bone_radius))


# --- the network -----------------------------------------------------------
def string_names(transverse: bool) -> list[str]:
    """Names of the network's strings, in the order they are added."""
    names = ["EE", "DI", "PI", "central_band", "proximal_slip", "terminal_slip"]
    for s in SIDES:
        names += [f"lateral_slip_{s}", f"lateral_band_{s}", f"offshoot_{s}", f"diagonal_{s}"]
        if transverse:
            names.append(f"transverse_{s}")
    return names


def _connections(transverse: bool, band: str = "c2_l") -> list[tuple[str, str, str, int]]:
    """(string, from node, to node, segments) of the network."""
    if band not in BANDS:
        raise ValueError(f"band must be one of {', '.join(BANDS)}, got {band!r}")
    out = [("EE", "EE_in", "C1", SEGMENTS["EE"]),
           ("DI", "DI_in", "I_r", SEGMENTS["DI"]),
           ("PI", "PI_in", "I_u", SEGMENTS["PI"]),
           ("central_band", "C1", "C2", SEGMENTS["central_band"]),
           ("proximal_slip", "C2", "PS", SEGMENTS["proximal_slip"]),
           ("terminal_slip", "T", "TS", SEGMENTS["terminal_slip"])]
    for s in SIDES:
        out += [(f"lateral_slip_{s}", f"I_{s}", f"L_{s}", SEGMENTS["lateral_slip"]),
                (f"lateral_band_{s}", f"L_{s}", "T", SEGMENTS["lateral_band"]),
                (f"offshoot_{s}", "C1", f"L_{s}", SEGMENTS["offshoot"]),
                (f"diagonal_{s}", f"I_{s}", "C2", SEGMENTS["diagonal"])]
        if transverse:
            a, z = ("C2", f"L_{s}") if band == "c2_l" else ("C1", f"I_{s}")
            out.append((f"transverse_{s}", a, z, SEGMENTS["transverse"]))
    return out


def input_directions(geometry: Geometry | None = None) -> dict:
    """Unit line of action of each input node's load (metacarpal frame)."""
    g = SCHEMATIC if geometry is None else geometry
    ee = np.asarray(EXTENSOR_LINE, float)
    di = np.asarray(g.interosseous_line, float)
    pi = di * np.array([1.0, -1.0, 1.0])
    return {"EE_in": ee / np.linalg.norm(ee), "DI_in": di / np.linalg.norm(di),
            "PI_in": pi / np.linalg.norm(pi)}


def loads_for(model: Model, loading, geometry: Geometry | None = None) -> np.ndarray:
    """User-node loads (n_user, 3) for a loading name or (EE, DI, PI) tensions in N.

    The lines of action are the model's own (``extras['geometry']``) unless
    ``geometry`` is given."""
    ee, di, pi = LOADINGS[loading] if isinstance(loading, str) else map(float, loading)
    if geometry is None:
        geometry = model.extras.get("_geometry") or SCHEMATIC
    d = input_directions(geometry)
    out = np.zeros((model.n_user_nodes, 3))
    for node, mag in (("EE_in", ee), ("DI_in", di), ("PI_in", pi)):
        out[model.node_index(node)] = mag * d[node]
    return out


def _node_positions(f: Finger, insertion: str, lift: float, g: Geometry,
                    inputs_on_line: bool = False) -> dict:
    if insertion not in g.insertion_fraction:
        raise ValueError(f"insertion must be one of {', '.join(g.insertion_fraction)}, "
                         f"got {insertion!r}")
    pos = {j: f.joints[j] for j in JOINTS}
    for name, (bone, frac, phi) in g.layout.items():
        frac = g.insertion_fraction[insertion] if frac is None else frac
        s = frac * g.segment_length[bone]
        if name == "DI_in":          # mirrored pair of input nodes
            pos["DI_in"] = f.surface(bone, s, phi, lift)
            pos["PI_in"] = f.surface(bone, s, -phi, lift)
        elif name in ("I", "L"):     # mirrored pair of side junctions
            pos[f"{name}_r"] = f.surface(bone, s, phi, lift)
            pos[f"{name}_u"] = f.surface(bone, s, -phi, lift)
        else:
            pos[name] = f.surface(bone, s, phi, lift)
    if inputs_on_line:               # where the tone holds them (module docstring)
        d = input_directions(g)
        pos["DI_in"] = pos["I_r"] + g.input_tendon_length * d["DI_in"]
        pos["PI_in"] = pos["I_u"] + g.input_tendon_length * d["PI_in"]
    pos["PS"] = f.surface("middle", g.ps_offset, 0.0)
    pos["TS"] = f.surface("distal", g.ts_offset, 0.0)
    return pos


def drape(model: Model, user_positions=None) -> np.ndarray:
    """All node positions (N, 3) as the solver starts from them: particles on
    the straight line between their string's ends, then every contact node
    pushed radially out of every bone capsule (two passes, as the kernel does)."""
    from .solver import expand_positions
    up = model.positions[: model.n_user_nodes] if user_positions is None else user_positions
    x = expand_positions(model, np.asarray(up, float))
    bones, radius = model.bone_nodes, model.bone_radius
    idx = np.nonzero(model.contact)[0]
    p = x[idx]
    for _ in range(2):
        for c in range(len(bones)):
            a, b = x[bones[c, 0]], x[bones[c, 1]]
            ab = b - a
            t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
            q = a + t[:, None] * ab
            d = p - q
            dist = np.linalg.norm(d, axis=1)
            inside = (dist < radius[c]) & (dist > 1e-12 * radius[c])
            p[inside] = q[inside] + d[inside] * (radius[c] / dist[inside])[:, None]
    x[idx] = p
    return x


def path_lengths(model: Model, positions: np.ndarray) -> np.ndarray:
    """Length (mm) of each named element along its path through ``positions`` (N, 3)."""
    return np.array([np.linalg.norm(np.diff(positions[p], axis=0), axis=1).sum()
                     for p in model.paths])


def _bone_gap(model: Model, p: np.ndarray, positions: np.ndarray):
    """(gap mm, outward unit normal) of point ``p`` to the nearest bone surface."""
    best, normal = np.inf, np.zeros(3)
    for c, (ia, ib) in enumerate(model.bone_nodes):
        a, b = positions[ia], positions[ib]
        ab = b - a
        t = min(max(float((p - a) @ ab / (ab @ ab)), 0.0), 1.0)
        d = p - (a + t * ab)
        dist = float(np.linalg.norm(d))
        if dist - model.bone_radius[c] < best:
            best, normal = dist - model.bone_radius[c], d / max(dist, 1e-300)
    return best, normal


FORM_REGULARISATION = 1e-9   # μ of form_find's least-norm choice


def form_find(model: Model, tone=TONE, positions: np.ndarray | None = None,
              contact_gap: float = 0.2) -> dict:
    """Tensions that make the drawn network an equilibrium under ``tone``
    (EE, DI, PI newtons), as described in the module docstring.

    ``positions`` (N, 3) default to `drape`; a free user node within
    ``contact_gap`` mm of a bone may be pushed by it.  Returns
    ``{"tension": (n_elements,) N (0 for non-strings), "contact": {node: N},
    "plane": {node: N}, "residual": N, "rest_length": (n_elements,) mm}`` where
    ``residual`` is the largest unbalanced force left on a free user node and
    ``rest_length`` = L / (1 + T / EA) for strings (the model's own otherwise)."""
    from scipy.optimize import lsq_linear

    x = drape(model) if positions is None else np.asarray(positions, float)
    nu = model.n_user_nodes
    free = [i for i in range(nu) if not model.fixed[i]]
    row = {i: 3 * k for k, i in enumerate(free)}
    strings = [k for k, e in enumerate(model.elements) if e.kind == STRING]
    cols, lower, upper = [], [], []
    A = np.zeros((3 * len(free), 0))
    blocks = []
    for k in strings:
        col = np.zeros(3 * len(free))
        p = model.paths[k]
        for end, nxt in ((p[0], p[1]), (p[-1], p[-2])):
            if end in row:
                u = x[nxt] - x[end]
                col[row[end]: row[end] + 3] += u / np.linalg.norm(u)
        blocks.append(col)
        cols.append(("tension", k))
        lower.append(0.0)
        upper.append(np.inf)
    for i in free:
        if model.contact[i]:
            gap, normal = _bone_gap(model, x[i], x)
            if gap <= contact_gap:
                col = np.zeros(3 * len(free))
                col[row[i]: row[i] + 3] = normal
                blocks.append(col)
                cols.append(("contact", i))
                lower.append(0.0)
                upper.append(np.inf)
        nrm = model.plane_normal[i]
        if np.any(nrm != 0):
            col = np.zeros(3 * len(free))
            col[row[i]: row[i] + 3] = nrm
            blocks.append(col)
            cols.append(("plane", i))
            lower.append(-np.inf)
            upper.append(np.inf)
    A = np.stack(blocks, axis=1)
    loads = loads_for(model, tuple(float(t) for t in tone))
    b = np.concatenate([loads[i] for i in free])
    reg = np.zeros((len(strings), len(cols)))
    reg[np.arange(len(strings)), np.arange(len(strings))] = math.sqrt(FORM_REGULARISATION)
    sol = lsq_linear(np.vstack([A, reg]), np.concatenate([-b, np.zeros(len(strings))]),
                     bounds=(lower, upper), method="bvls", tol=1e-14, max_iter=10_000)
    v = sol.x
    unbalanced = (A @ v + b).reshape(-1, 3)
    tension = np.zeros(model.n_elements)
    out = {"contact": {}, "plane": {}}
    for (kind, j), val in zip(cols, v):
        if kind == "tension":
            tension[j] = val
        else:
            out[kind][model.node_names[j]] = float(val)
    lengths = path_lengths(model, x)
    rest = model.named_rest_lengths().copy()
    for k in strings:
        e = model.elements[k]
        rest[k] = lengths[k] / (1.0 + tension[k] / (e.modulus * e.area))
    out.update(tension=tension, residual=float(np.linalg.norm(unbalanced, axis=1).max()),
               rest_length=rest)
    return out


def _draft(v: Variant, v_name: str, angles, topology: str, insertion: str, g: Geometry,
           lift: float, name: str | None, pname: str) -> Model:
    """The network drawn on the finger, rest lengths = drawn path lengths, no loads."""
    f = finger(angles, g)
    pos = _node_positions(f, insertion, lift, g, v.inputs_on_line)
    b = ModelBuilder(name or f"winslow {topology} {insertion} {pname}")
    for j in JOINTS:
        b.add_node(j, pos[j], fixed=True)
    for n in ("EE_in", "DI_in", "PI_in"):
        b.add_node(n, pos[n])
    for n in ("C1", "C2"):
        b.add_node(n, pos[n], plane=MIDLINE)
    for n in ("I_r", "I_u", "L_r", "L_u", "T"):
        b.add_node(n, pos[n])
    b.add_node("PS", pos["PS"], fixed=True)
    b.add_node("TS", pos["TS"], fixed=True)
    for s, a, z, seg in _connections(topology == "with_transverse", v.band):
        b.add_string(s, a, z, modulus=TENDON_MODULUS, radius=TENDON_RADIUS, segments=seg)
    for k, bone in enumerate(BONES):
        b.add_bone(bone, JOINTS[k], JOINTS[k + 1], g.bone_radius[bone])
    b.extras["case"] = {"topology": topology, "insertion": insertion, "posture": pname,
                        "loading": "none", "mcp": angles[0], "pip": angles[1],
                        "dip": angles[2], "variant": v_name}
    draft = b.finalize()
    kinds = np.array([e.kind for e in draft.elements])
    x = drape(draft)
    rest = draft.named_rest_lengths().copy()
    rest[kinds == STRING] = path_lengths(draft, x)[kinds == STRING]
    return _remodel(draft, rest=rest, positions=x, extras={"_geometry": g})


def _remodel(model: Model, rest=None, positions=None, loads=None, extras=None,
             name=None) -> Model:
    """A copy with other rest lengths / all-node positions / loads (N, 3) and its
    own extras (public ones copied, private ones only as given)."""
    m = model if rest is None else model.with_rest_lengths(rest)
    ex = {k: (dict(v) if isinstance(v, dict) else v) for k, v in model.extras.items()
          if not k.startswith("_")}
    ex.update({k: v for k, v in model.extras.items() if k in ("_geometry", "_form")})
    ex.update(extras or {})
    kw = {"extras": ex}
    for key, val in (("positions", positions), ("loads", loads)):
        if val is not None:
            arr = np.array(val, float)
            arr.setflags(write=False)
            kw[key] = arr
    if name is not None:
        kw["name"] = name
    return dataclasses.replace(m, **kw)


SETTLE_MAX_ITER = 10_000   # sweeps; settling needs < 5,000 where it converges


def _tone_loads(model: Model, g: Geometry) -> np.ndarray:
    full = np.zeros((model.n_nodes, 3))
    full[: model.n_user_nodes] = loads_for(model, TONE, g)
    return full


def same_bones(models: list) -> list:
    """Indices of ``models`` grouped by their bone radii: a batched solve takes
    the bones' capsules from its first model (radii are not a batched override),
    so only networks with equal radii may share a batch."""
    groups: dict = {}
    for i, m in enumerate(models):
        groups.setdefault(tuple(np.round(m.bone_radius, 12)), []).append(i)
    return list(groups.values())


def _form_found(drafts: list, geoms: list) -> list:
    """Form-find a list of drafts of one structure: `form_find` at each drawing,
    then a batched relaxation under the tone, one batch per set of bone radii
    (the drawing is in general not exactly balanced; the settled network is the
    variant's drawn network)."""
    from .solver import solve
    forms = [form_find(d) for d in drafts]
    rest = np.stack([f["rest_length"] for f in forms])
    tone = np.stack([_tone_loads(d, g) for d, g in zip(drafts, geoms)])
    settled = [None] * len(drafts)
    for idx in same_bones(drafts):
        r = solve(drafts[idx[0]], positions=np.stack([drafts[i].positions for i in idx]),
                  rest_length=rest[idx], loads=tone[idx], max_iter=SETTLE_MAX_ITER)
        for j, i in enumerate(idx):
            settled[i] = (r, j)
    out = []
    nu = drafts[0].n_user_nodes
    for i, (d, f) in enumerate(zip(drafts, forms)):
        r, b = settled[i]
        moved = np.linalg.norm(r.positions[b, :nu] - d.positions[:nu], axis=1)
        moved[d.fixed[:nu]] = 0.0
        form = {"tension": f["tension"], "residual": f["residual"],
                "settled": bool(r.converged[b]), "settle_sweeps": int(r.iterations[b]),
                "settle_move": float(moved.max()),
                "settle_move_node": d.node_names[int(np.argmax(moved))],
                "tone_tension": r.tension[b].copy()}
        out.append(_remodel(d, rest=rest[i], positions=r.positions[b],
                            extras={"_form": form}))
    return out


def networks(variant=DEFAULT_VARIANT, topology: str = "without_transverse",
             postures=("extended", "flexed"), insertions=INSERTIONS, geometries=(None,),
             lift: float = 0.05) -> list:
    """Unloaded models of one structure for every geometry × insertion × posture
    (that order, postures as names or (name, (MCP, PIP, DIP)) pairs), with rest
    lengths and start positions by ``variant.rest``; form-found networks are
    settled in one batched solve.  Each model's ``extras['case']`` names its
    factors; `with_loading` loads it."""
    v = get_variant(variant)
    v_name = variant if isinstance(variant, str) else "custom"
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {', '.join(TOPOLOGIES)}, got {topology!r}")
    if v.rest not in REST_RULES:
        raise ValueError(f"rest must be one of {', '.join(REST_RULES)}, got {v.rest!r}")
    plist = []
    for p in postures:
        if isinstance(p, str):
            plist.append((p, posture_angles(p)))
        elif len(p) == 2 and not isinstance(p[1], (int, float)):
            plist.append((str(p[0]), posture_angles(p[1])))
        else:
            a = posture_angles(p)
            plist.append(("mcp{:g}-pip{:g}-dip{:g}".format(*a), a))
    geoms = [LAYOUTS[v.layout] if g is None else g for g in geometries]
    keys = [(gi, ins, pname, angles) for gi in range(len(geoms)) for ins in insertions
            for pname, angles in plist]
    drafts = [_draft(v, v_name, angles, topology, ins, geoms[gi], lift, None, pname)
              for gi, ins, pname, angles in keys]
    if v.rest == "draped":
        return drafts
    if v.rest == "tone":
        return _form_found(drafts, [geoms[k[0]] for k in keys])
    # reference: the form-found networks of the reference posture keep their rest
    # lengths in every posture
    ref_angles = POSTURES[REFERENCE_POSTURE]
    ref_keys = [(gi, ins) for gi in range(len(geoms)) for ins in insertions]
    ref = _form_found([_draft(v, v_name, ref_angles, topology, ins, geoms[gi], lift, None,
                              REFERENCE_POSTURE) for gi, ins in ref_keys],
                      [geoms[gi] for gi, _ in ref_keys])
    ref = dict(zip(ref_keys, ref))
    out = []
    for (gi, ins, pname, angles), d in zip(keys, drafts):
        r = ref[(gi, ins)]
        if np.allclose(angles, ref_angles):
            out.append(_remodel(r, extras={"case": dict(d.extras["case"])}))
        else:
            out.append(_remodel(d, rest=r.named_rest_lengths(),
                                extras={"_form": r.extras["_form"]}))
    return out


def with_loading(model: Model, loading, name: str | None = None) -> Model:
    """A copy of an unloaded network loaded by ``loading`` (a name from
    `LOADINGS` or (EE, DI, PI) newtons); ``extras['case']['loading']`` names it."""
    g = model.extras.get("_geometry") or SCHEMATIC
    lname = loading if isinstance(loading, str) else "EE{:g}-DI{:g}-PI{:g}".format(*loading)
    full = np.zeros((model.n_nodes, 3))
    full[: model.n_user_nodes] = loads_for(model, loading, g)
    case = dict(model.extras.get("case", {}), loading=lname)
    c = case
    return _remodel(model, loads=full, extras={"case": case},
                    name=name or f"winslow {c.get('variant', '')} {c.get('topology')} "
                                 f"{c.get('insertion')} {c.get('posture')} {lname}".replace("  ", " "))


def winslow(posture="extended", topology: str = "without_transverse",
            insertion: str = "proximal", loading="extensor", *, variant=DEFAULT_VARIANT,
            geometry: Geometry | None = None, lift: float = 0.05,
            name: str | None = None) -> Model:
    """Winslow's rhombus on the finger in ``posture`` (name or (MCP, PIP, DIP)
    degrees), ``topology`` 'without_transverse' or 'with_transverse',
    ``insertion`` of the cross strings 'proximal' or 'distal', loaded by
    ``loading`` (a name from `LOADINGS` or (EE, DI, PI) newtons), for a
    ``variant`` (name in `VARIANTS` or a `Variant`) of the modelling choices.

    ``geometry`` replaces the variant's layout (`LAYOUTS[variant.layout]`),
    e.g. a sampled finger.  Strings start ``lift`` mm above the bone surfaces;
    rest lengths and the start follow ``variant.rest`` (see `networks`).
    ``model.extras['case']`` records the factors and the variant;
    ``extras['_form']`` the form-finding of form-found variants (tensions,
    residual at the drawing, how far settling moved a node)."""
    p = posture if isinstance(posture, str) else ("mcp{:g}-pip{:g}-dip{:g}".format(
        *posture_angles(posture)), posture_angles(posture))
    m = networks(variant, topology, [p], [insertion], [geometry], lift)[0]
    return with_loading(m, loading, name)


def lateral_band_angle_at_pip(model: Model, positions: np.ndarray, side: str = "r") -> float:
    """Where the lateral band crosses the PIP (Harris & Rutledge 1972): the
    angle (degrees) of its crossing point round the joint from dorsal (0°)
    towards its side (90° = level with the joint centre, > 90° palmar of it),
    in the plane through the PIP centre that bisects the proximal and middle
    phalanges.  ``positions`` (N, 3) of all nodes."""
    pip = positions[model.node_index("PIP")]
    a = pip - positions[model.node_index("MCP")]
    c = positions[model.node_index("DIP")] - pip
    normal = a / np.linalg.norm(a) + c / np.linalg.norm(c)
    normal /= np.linalg.norm(normal)
    side_axis = np.array([0.0, 1.0 if side == "r" else -1.0, 0.0])
    dorsal = np.cross(normal, np.array([0.0, 1.0, 0.0]))   # x × y = z at 0° flexion
    dorsal /= np.linalg.norm(dorsal)
    p = positions[model.paths[model.element_index(f"lateral_band_{side}")]]
    h = (p - pip) @ normal
    k = int(np.nonzero(np.diff(np.sign(h)) != 0)[0][0]) if np.any(np.diff(np.sign(h))) else (
        int(np.argmin(np.abs(h))) if len(h) > 1 else 0)
    k = min(k, len(p) - 2)
    t = h[k] / (h[k] - h[k + 1]) if h[k] != h[k + 1] else 0.0
    q = p[k] + t * (p[k + 1] - p[k]) - pip
    return float(math.degrees(math.atan2(q @ side_axis, q @ dorsal)))


# --- element groups (for tables and figures) ---------------------------------
def mirror_name(element: str) -> str:
    """The mirror-image element (radial ↔ ulnar); midline elements map to themselves."""
    if element == "DI":
        return "PI"
    if element == "PI":
        return "DI"
    if element.endswith("_r"):
        return element[:-2] + "_u"
    if element.endswith("_u"):
        return element[:-2] + "_r"
    return element


def inside_bones(model: Model, positions: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Depth (mm) by which each contact node lies inside its deepest bone
    capsule (0 when outside every bone), for positions (N, 3)."""
    depth = np.zeros(model.n_nodes)
    for c, (ia, ib) in enumerate(model.bone_nodes):
        a, b = positions[ia], positions[ib]
        ab = b - a
        t = np.clip((positions - a) @ ab / (ab @ ab), 0.0, 1.0)
        dist = np.linalg.norm(positions - (a + t[:, None] * ab), axis=1)
        depth = np.maximum(depth, model.bone_radius[c] * (1 - tol) - dist)
    depth[~model.contact] = 0.0
    return np.maximum(depth, 0.0)


# --- the drawing (Fig. 3) ------------------------------------------------------
_GROUP_COLORS = {"EE": "#1f4e9c", "DI": "#b5367a", "PI": "#b5367a", "central_band": "#1f4e9c",
                 "proximal_slip": "#d62728", "terminal_slip": "#d62728",
                 "lateral_slip": "#b5367a", "lateral_band": "#2ca02c", "offshoot": "#ff7f0e",
                 "diagonal": "#8c564b", "transverse": "#17becf"}


def _group(element: str) -> str:
    for key in sorted(_GROUP_COLORS, key=len, reverse=True):
        if element == key or element.startswith(key + "_"):
            return key
    return element


def _capsule_outline(a2: np.ndarray, b2: np.ndarray, r: float) -> np.ndarray:
    """Silhouette (M, 2) of a capsule whose axis projects to a2–b2."""
    d = b2 - a2
    ang = math.atan2(d[1], d[0])
    arc1 = np.linspace(ang + np.pi / 2, ang + 3 * np.pi / 2, 30)
    arc2 = np.linspace(ang - np.pi / 2, ang + np.pi / 2, 30)
    return np.vstack([a2 + r * np.c_[np.cos(arc1), np.sin(arc1)],
                      b2 + r * np.c_[np.cos(arc2), np.sin(arc2)]])


_LABELLED = ("EE", "DI", "PI", "central_band", "proximal_slip", "terminal_slip", "lateral_band")
_LEGEND = [("lateral_slip", "lateral_slip_r/u: I → L"), ("offshoot", "offshoot_r/u: C1 → L (cross string)"),
           ("diagonal", "diagonal_r/u: I → C2 (cross string)"),
           ("transverse", "transverse_r/u: C2 → L (optional; variant transverse_c1_i: C1 → I)")]


def draw_network(path, posture="extended", variant=DEFAULT_VARIANT) -> None:
    """Draw which node joins which: dorsal and side views of the network's start
    configuration on the bones (``with_transverse``, proximal insertion, of
    ``variant`` — for form-found variants the network settled under the tone; the
    optional transverse bands dashed; hollow circles and arrows show where the
    distal insertion moves the cross strings' insertion nodes).  PNG at ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prox = winslow(posture, "with_transverse", "proximal", variant=variant)
    dist = winslow(posture, "with_transverse", "distal", variant=variant)
    x = drape(prox)
    f = finger(posture)
    fig, axes = plt.subplots(2, 1, figsize=(11, 8.5), gridspec_kw={"height_ratios": [1.25, 1]})
    views = [(axes[0], 1, "dorsal view (x distal →, y radial ↑)"),
             (axes[1], 2, "side view from the radial side (x distal →, z dorsal ↑); "
                          "ulnar half not drawn")]
    for ax, j, title in views:
        near = (lambda name: not name.endswith("_u") and name != "PI_in" and name != "PI") \
            if j == 2 else (lambda name: True)
        for k, bone in enumerate(BONES):
            a, b = f.joints[JOINTS[k]], f.joints[JOINTS[k + 1]]
            o = _capsule_outline(a[[0, j]], b[[0, j]], BONE_RADIUS[bone])
            ax.fill(o[:, 0], o[:, 1], color="#efe6d2", ec="#b8a888", lw=1, zorder=k * 0.1)
            if j == 2:
                c = (a + b) / 2
                ax.text(c[0], c[2], bone, ha="center", va="center", fontsize=8,
                        color="#8a7a5a", zorder=1)
        for k, e in enumerate(prox.elements):
            if e.kind != STRING or not near(e.name):
                continue
            pts = x[prox.paths[k]]
            g = _group(e.name)
            ax.plot(pts[:, 0], pts[:, j], "--" if g == "transverse" else "-",
                    color=_GROUP_COLORS[g], lw=2, zorder=3)
            if j == 1 and g in _LABELLED:
                p = pts[len(pts) // 2]
                ax.annotate(e.name, (p[0], p[1]), fontsize=6.5, color=_GROUP_COLORS[g],
                            xytext=(2, 3 if p[1] >= 0 else -10), textcoords="offset points",
                            zorder=5)
        for n, name in enumerate(prox.node_names):
            if not near(name):
                continue
            p = prox.positions[n]
            fixed = bool(prox.fixed[n])
            plane = bool(np.any(prox.plane_normal[n] != 0))
            face = ("white" if plane else "#d62728" if name in ("PS", "TS")
                    else "#222" if fixed else "#666")
            ax.plot(p[0], p[j], ls="none", marker="s" if fixed else "o", ms=6 if fixed else 5,
                    mfc=face, mec="#222", zorder=6)
            below = j == 1 and p[1] < 0
            ax.annotate(name, (p[0], p[j]), fontsize=7.5, fontweight="bold",
                        xytext=(-4, -11 if below else 6), textcoords="offset points", zorder=7)
            if name in ("C2", "L_r", "L_u"):
                q = dist.positions[dist.node_index(name)]
                ax.plot(q[0], q[j], "o", mfc="none", mec="#444", ms=6, zorder=6)
                ax.annotate("", (q[0], q[j]), (p[0], p[j]),
                            arrowprops=dict(arrowstyle="->", color="#444", lw=0.8), zorder=6)
        for node, d in input_directions().items():
            if near(node):
                p = prox.positions[prox.node_index(node)]
                ax.annotate("", (p[0] + 12 * d[0], p[j] + 12 * d[j]), (p[0], p[j]),
                            arrowprops=dict(arrowstyle="-|>", color="#b5367a", lw=1.5),
                            zorder=6)
        if j == 1:
            from matplotlib.lines import Line2D
            ax.legend([Line2D([], [], color=_GROUP_COLORS[g], lw=2, ls="--" if g == "transverse"
                              else "-") for g, _ in _LEGEND], [t for _, t in _LEGEND],
                      fontsize=7, loc="upper right", framealpha=0.9)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlim(-35, f.joints["TIP"][0] + 8)
        ax.grid(alpha=0.2)
    axes[0].set_ylim(-16, 16)
    vname = variant if isinstance(variant, str) else "custom"
    fig.suptitle(f"Winslow's rhombus on the index finger, variant {vname}, " + "%s posture (mm)\n"
                 "white: central-band nodes held to the midline · red squares: insertions "
                 "(fixed) · black squares: joints (fixed)\narrows: input loads · dashed: "
                 "optional transverse bands · hollow circles: distal insertion of the cross "
                 "strings" % (posture if isinstance(posture, str) else "given"), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    """``python -m ti_tendon.finger [--out PATH] [--posture extended|flexed]``:
    draw the network figure (default ``winslow_network.png`` in the current
    folder; the repository's ``docs/winslow_network.png`` is only rewritten
    when asked for with ``--out``).  A bad path: one line, exit 2."""
    import argparse
    import sys

    from .artifacts import check_output_file
    from .errors import InputError

    p = argparse.ArgumentParser(prog="python -m ti_tendon.finger",
                                description="Draw the finger's Winslow network (PNG).",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="winslow_network.png", help="where to write the PNG")
    p.add_argument("--posture", default="extended", choices=sorted(POSTURES),
                   help="finger posture drawn")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        check_output_file(args.out, "figure")
    except InputError as exc:
        print(f"python -m ti_tendon.finger: {exc}", file=sys.stderr)
        return 2
    draw_network(args.out, args.posture)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

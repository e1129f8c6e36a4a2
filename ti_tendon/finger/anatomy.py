"""The finger's catalogue: bones, postures, loadings, where the network's nodes
sit, and the study's variants — every number with its source (paper §II-C,
Figs. 3 and 4; issue 11).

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

Sources, per number below: *paper* — Valero-Cuevas et al. 2007, §II-C;
*An/Buchner* — the segment lengths above; *Zancolli* — the anatomical layout
below; *ours* — a modelling choice of this package, with its reason.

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
"""
from __future__ import annotations

from dataclasses import dataclass, field

BONES = ("metacarpal", "proximal", "middle", "distal")          # paper
JOINTS = ("CMC", "MCP", "PIP", "DIP", "TIP")                    # bone ends, proximal first
# mm, An/Buchner (index finger)
SEGMENT_LENGTH = {"metacarpal": 68.1, "proximal": 39.8, "middle": 22.4, "distal": 15.8}
BONE_RADIUS = {"metacarpal": 10.0, "proximal": 8.0, "middle": 6.0, "distal": 4.0}  # mm, paper
TENDON_MODULUS = 1000.0   # MPa (1 GPa), paper
TENDON_RADIUS = 0.5       # mm, paper

# MCP, PIP, DIP flexion in degrees, ad-abduction neutral: paper
POSTURES = {"extended": (10.0, 10.0, 10.0), "flexed": (45.0, 45.0, 10.0)}
LOADINGS = {"extensor": (100.0, 10.0, 10.0),          # EE, DI, PI tensions, N: paper
            "interosseous": (10.0, 100.0, 100.0),
            "full": (100.0, 100.0, 100.0)}
TONE = (10.0, 10.0, 10.0)   # N at EE, DI, PI: the muscle tone, paper
TOPOLOGIES = ("without_transverse", "with_transverse")   # paper
INSERTIONS = ("proximal", "distal")                      # paper
MIDLINE = ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))   # plane (point, normal): y = 0, paper

# Line of action of the radial (DI) input in the metacarpal frame: proximal,
# palmar and slightly outward; the ulnar (PI) one is its mirror image (y → −y).
# Ours: the paper gives no direction; this one runs beside the metacarpal.
INTEROSSEOUS_LINE = (-1.0, 0.15, -0.25)
EXTENSOR_LINE = (-1.0, 0.0, 0.0)   # along the metacarpal axis (ours)
INPUT_TENDON_LENGTH = 20.0   # mm from I_s to DI_in/PI_in on the line of action (ours)

# Where the user nodes sit: (bone, fraction of the bone's length from its
# proximal joint, angle from dorsal towards radial in degrees).  Side nodes are
# given for the radial side; the ulnar ones mirror them.  Schematic layout: ours
# (the module docstring says why C1 and I sit at 37 %); anatomical: Zancolli.
INSERTION_FRACTION = {"proximal": 0.55, "distal": 0.80}   # C2, L_s on the proximal phalanx (ours)
LAYOUT = {
    "EE_in": ("metacarpal", 0.60, 0.0),
    "DI_in": ("metacarpal", 0.85, 100.0),
    "C1": ("proximal", 0.37, 0.0),
    "I": ("proximal", 0.37, 75.0),
    "C2": ("proximal", None, 0.0),      # INSERTION_FRACTION
    "L": ("proximal", None, 75.0),      # INSERTION_FRACTION
    "T": ("middle", 0.60, 0.0),
}
PS_OFFSET = 6.0   # mm distal of the PIP on the middle phalanx, outside the r=8 bulge (ours)
TS_OFFSET = 5.0   # mm distal of the DIP on the distal phalanx, outside the r=6 bulge (ours)

# Segments per string: fixed per string (one structure for every posture and
# insertion), about 1.5–2.5 mm each where the string wraps (ours: sampling only).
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
    'draped', 'tone', 'tone_shared' or 'reference' (how rest lengths are set;
    `finger.form`), ``layout``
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
REST_RULES = ("draped", "tone", "tone_shared", "reference")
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
    "rest_tone_shared": Variant(
        "c2_l", "tone_shared", "schematic",
        "as transverse_c2_l, but form-found with the tone shared by every string "
        "that can carry it (the balancing tensions that maximise the smallest "
        "string tension, a linear programme) instead of the least-norm tensions"),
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


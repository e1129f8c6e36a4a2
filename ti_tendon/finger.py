"""A generic 3-D index finger and Winslow's rhombus draped over it (paper §II-C,
Figs. 3 and 4).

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
geometry of the wraps.

The network (see ``docs/winslow_network.png``, drawn by `draw_network`), per
side s ∈ {r (radial, +y), u (ulnar, −y)}; user nodes

  EE_in, DI_in, PI_in   input nodes (free, loaded): the extrinsic extensor on
                        the dorsal midline of the metacarpal, the dorsal (radial)
                        and palmar (ulnar) interosseous on the sides of the
                        metacarpal head;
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
  proximal_slip    C2 → PS        (output 1)
  lateral_slip_s   I_s → L_s      interosseous fibres joining the lateral band
  lateral_band_s   L_s → T
  terminal_slip    T → TS         (output 2)
  offshoot_s       C1 → L_s       lateral offshoot of the extensor (cross string)
  diagonal_s       I_s → C2       diagonal band of the interosseous (cross string)
  transverse_s     C1 → I_s       optional transverse band (Garcia-Elias)

The offshoot and the diagonal band of a side cross each other (they pass
without touching).  The paper places the transverse band only as "central ↔
lateral"; we run it from C1 to I_s, at the level of the interosseous hood.  A
band C2 → L_s drawn just taut goes slack in every case (the lateral bands move
towards the midline under load), so that topology would change nothing.

C1 and I_s sit at 37 % of the proximal phalanx so that, under load, no string
is pulled into the concave crease where the metacarpal's r = 10 mm end sphere
meets the r = 8 mm proximal phalanx: the solver keeps one contact normal per
node, and a particle held by two capsules at once does not converge (with C1
and I_s at 25 % the flexed/with-transverse/proximal/full case stalls at a
6 N residual).  The *insertion* of the cross strings (on the lateral band at
L_s and on the central band at C2) is ``proximal`` (55 % of the proximal
phalanx) or ``distal`` (80 %); that moves nodes, not connections, so every
posture and insertion of one topology shares one structure and is solved in one
batch.

Rest lengths are the strings' draped lengths in the posture being built: the
network is drawn just taut on the bones of that posture (the straight line
between its end nodes, each particle pushed radially out of the bones exactly
as the solver's start does), so the equilibrium comes from the loads alone.
Start positions lie on the bone surfaces (contact nodes start outside).

Loads: EE pulls along −x (the metacarpal axis); DI and PI pull proximally and
somewhat palmarly and outwards, along their muscles' line of action beside the
metacarpal (`INTEROSSEOUS_LINE`), fixed in the metacarpal frame for every
posture.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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
TOPOLOGIES = ("without_transverse", "with_transverse")
INSERTIONS = ("proximal", "distal")
MIDLINE = ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))   # plane (point, normal): y = 0

# Line of action of the radial (DI) input in the metacarpal frame: proximal,
# palmar and slightly outward; the ulnar (PI) one is its mirror image (y → −y).
INTEROSSEOUS_LINE = (-1.0, 0.15, -0.25)
EXTENSOR_LINE = (-1.0, 0.0, 0.0)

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

    def surface(self, bone: str, s: float, phi: float, lift: float = 0.0) -> np.ndarray:
        """Point ``s`` mm from the bone's proximal joint along its axis, on its
        surface (plus ``lift`` mm) at angle ``phi`` degrees from dorsal towards
        radial (+y)."""
        base = self.joints[JOINTS[BONES.index(bone)]]
        a = math.radians(phi)
        out = math.cos(a) * self.dorsal[bone] + math.sin(a) * np.array([0.0, 1.0, 0.0])
        return base + s * self.axis[bone] + (BONE_RADIUS[bone] + lift) * out


def finger(posture="extended") -> Finger:
    """The finger in a posture (a name from `POSTURES` or (MCP, PIP, DIP) degrees)."""
    mcp, pip, dip = posture_angles(posture)
    total = {"metacarpal": 0.0, "proximal": mcp, "middle": mcp + pip, "distal": mcp + pip + dip}
    axis = {b: _rot_y(total[b]) @ np.array([1.0, 0.0, 0.0]) for b in BONES}
    dorsal = {b: _rot_y(total[b]) @ np.array([0.0, 0.0, 1.0]) for b in BONES}
    joints = {"MCP": np.zeros(3)}
    joints["CMC"] = -SEGMENT_LENGTH["metacarpal"] * axis["metacarpal"]
    joints["PIP"] = joints["MCP"] + SEGMENT_LENGTH["proximal"] * axis["proximal"]
    joints["DIP"] = joints["PIP"] + SEGMENT_LENGTH["middle"] * axis["middle"]
    joints["TIP"] = joints["DIP"] + SEGMENT_LENGTH["distal"] * axis["distal"]
    return Finger((mcp, pip, dip), joints, axis, dorsal)


# --- the network -----------------------------------------------------------
def string_names(transverse: bool) -> list[str]:
    """Names of the network's strings, in the order they are added."""
    names = ["EE", "DI", "PI", "central_band", "proximal_slip", "terminal_slip"]
    for s in SIDES:
        names += [f"lateral_slip_{s}", f"lateral_band_{s}", f"offshoot_{s}", f"diagonal_{s}"]
        if transverse:
            names.append(f"transverse_{s}")
    return names


def _connections(transverse: bool) -> list[tuple[str, str, str, int]]:
    """(string, from node, to node, segments) of the network."""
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
            out.append((f"transverse_{s}", "C1", f"I_{s}", SEGMENTS["transverse"]))
    return out


def input_directions() -> dict:
    """Unit line of action of each input node's load (metacarpal frame)."""
    ee = np.asarray(EXTENSOR_LINE, float)
    di = np.asarray(INTEROSSEOUS_LINE, float)
    pi = di * np.array([1.0, -1.0, 1.0])
    return {"EE_in": ee / np.linalg.norm(ee), "DI_in": di / np.linalg.norm(di),
            "PI_in": pi / np.linalg.norm(pi)}


def loads_for(model: Model, loading) -> np.ndarray:
    """User-node loads (n_user, 3) for a loading name or (EE, DI, PI) tensions in N."""
    ee, di, pi = LOADINGS[loading] if isinstance(loading, str) else map(float, loading)
    d = input_directions()
    out = np.zeros((model.n_user_nodes, 3))
    for node, mag in (("EE_in", ee), ("DI_in", di), ("PI_in", pi)):
        out[model.node_index(node)] = mag * d[node]
    return out


def _node_positions(f: Finger, insertion: str, lift: float) -> dict:
    if insertion not in INSERTION_FRACTION:
        raise ValueError(f"insertion must be one of {', '.join(INSERTION_FRACTION)}, "
                         f"got {insertion!r}")
    pos = {j: f.joints[j] for j in JOINTS}
    for name, (bone, frac, phi) in LAYOUT.items():
        frac = INSERTION_FRACTION[insertion] if frac is None else frac
        s = frac * SEGMENT_LENGTH[bone]
        if name == "DI_in":          # mirrored pair of input nodes
            pos["DI_in"] = f.surface(bone, s, phi, lift)
            pos["PI_in"] = f.surface(bone, s, -phi, lift)
        elif name in ("I", "L"):     # mirrored pair of side junctions
            pos[f"{name}_r"] = f.surface(bone, s, phi, lift)
            pos[f"{name}_u"] = f.surface(bone, s, -phi, lift)
        else:
            pos[name] = f.surface(bone, s, phi, lift)
    pos["PS"] = f.surface("middle", PS_OFFSET, 0.0)
    pos["TS"] = f.surface("distal", TS_OFFSET, 0.0)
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


def winslow(posture="extended", topology: str = "without_transverse",
            insertion: str = "proximal", loading="extensor", *, lift: float = 0.05,
            name: str | None = None) -> Model:
    """Winslow's rhombus on the finger in ``posture`` (name or (MCP, PIP, DIP)
    degrees), ``topology`` 'without_transverse' or 'with_transverse',
    ``insertion`` of the cross strings 'proximal' or 'distal', loaded by
    ``loading`` (a name from `LOADINGS` or (EE, DI, PI) newtons).

    Strings start ``lift`` mm above the bone surfaces and are just taut there
    (rest length = draped length).  ``model.extras['case']`` records the factors.
    """
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {', '.join(TOPOLOGIES)}, got {topology!r}")
    angles = posture_angles(posture)
    f = finger(angles)
    pos = _node_positions(f, insertion, lift)
    transverse = topology == "with_transverse"
    pname = posture if isinstance(posture, str) else "mcp{:g}-pip{:g}-dip{:g}".format(*angles)
    lname = loading if isinstance(loading, str) else "EE{:g}-DI{:g}-PI{:g}".format(*loading)
    b = ModelBuilder(name or f"winslow {topology} {insertion} {pname} {lname}")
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
    conns = _connections(transverse)
    for s, a, z, seg in conns:
        b.add_string(s, a, z, modulus=TENDON_MODULUS, radius=TENDON_RADIUS, segments=seg)
    for k, bone in enumerate(BONES):
        b.add_bone(bone, JOINTS[k], JOINTS[k + 1], BONE_RADIUS[bone])
    b.extras["case"] = {"topology": topology, "insertion": insertion, "posture": pname,
                        "loading": lname, "mcp": angles[0], "pip": angles[1],
                        "dip": angles[2]}
    draft = b.finalize()
    # Rest lengths: the draped lengths in this posture (just taut).
    lengths = path_lengths(draft, drape(draft))
    rest = draft.named_rest_lengths().copy()
    kinds = np.array([e.kind for e in draft.elements])
    rest[kinds == STRING] = lengths[kinds == STRING]
    model = draft.with_rest_lengths(rest)
    loads = loads_for(model, loading)
    full = np.zeros((model.n_nodes, 3))
    full[: model.n_user_nodes] = loads
    import dataclasses
    ro = full.copy()
    ro.setflags(write=False)
    return dataclasses.replace(model, loads=ro)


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
           ("transverse", "transverse_r/u: C1 → I (optional)")]


def draw_network(path, posture="extended") -> None:
    """Draw which node joins which: dorsal and side views of the network's start
    configuration on the bones (``with_transverse``, proximal insertion; the
    optional transverse bands dashed; hollow circles and arrows show where the
    distal insertion moves the cross strings' insertion nodes).  PNG at ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prox = winslow(posture, "with_transverse", "proximal")
    dist = winslow(posture, "with_transverse", "distal")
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
    fig.suptitle("Winslow's rhombus on the index finger, %s posture (mm)\n"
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

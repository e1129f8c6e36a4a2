"""The finger in a posture (kinematics) and Winslow's rhombus drawn on it
(drafting): node positions, strings, loads, the draped start.

The network (see ``docs/winslow_network.png``, drawn by `ti_tendon.finger.draw`), per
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

from ..builder import ModelBuilder
from ..model import STRING, Model
from ..physics import capsule_surface_point
from .anatomy import (BANDS, BONE_RADIUS, BONES, EXTENSOR_LINE, JOINTS, LOADINGS, MIDLINE,
                      POSTURES, SCHEMATIC, SEGMENTS, SIDES, TENDON_MODULUS, TENDON_RADIUS,
                      Geometry, Variant)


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


def named_postures(postures) -> list[tuple[str, tuple[float, float, float]]]:
    """[(name, (MCP, PIP, DIP) degrees)] from posture names, (name, angles)
    pairs, bare angle triples (named ``mcpA-pipB-dipC``) or a mapping
    {name: posture name or angles}."""
    if isinstance(postures, dict):
        return [(str(k), posture_angles(v)) for k, v in postures.items()]
    out = []
    for p in postures:
        if isinstance(p, str):
            out.append((p, posture_angles(p)))
        elif len(p) == 2 and not isinstance(p[1], (int, float)):
            out.append((str(p[0]), posture_angles(p[1])))
        else:
            a = posture_angles(p)
            out.append(("mcp{:g}-pip{:g}-dip{:g}".format(*a), a))
    return out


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
    """All node positions (N, 3) as the solver starts from them, mm: particles
    on the straight line between their string's ends, then every contact node
    inside a bone capsule put on its surface (`ti_tendon.physics.
    capsule_surface_point`, radially from the axis; two passes over the bones,
    as the kernel does)."""
    from ..solver import expand_positions
    up = model.positions[: model.n_user_nodes] if user_positions is None else user_positions
    x = expand_positions(model, np.asarray(up, float))
    idx = np.nonzero(model.contact)[0]
    p = x[idx]
    for _ in range(2):
        for (ia, ib), r in zip(model.bone_nodes, model.bone_radius):
            surface, _, dist = capsule_surface_point(p, x[ia], x[ib], r)
            inside = dist < r          # (a point on the axis has no normal: it stays)
            p[inside] = surface[inside]
    x[idx] = p
    return x


def path_lengths(model: Model, positions: np.ndarray) -> np.ndarray:
    """Length (mm) of each named element along its path through ``positions`` (N, 3)."""
    return np.array([np.linalg.norm(np.diff(positions[p], axis=0), axis=1).sum()
                     for p in model.paths])


def draft(v: Variant, v_name: str, angles, topology: str, insertion: str, g: Geometry,
          lift: float, name: str | None, pname: str) -> Model:
    """The network of variant ``v`` (named ``v_name``) drawn on the finger in
    posture ``angles`` (MCP, PIP, DIP degrees, named ``pname``), strings ``lift`` mm
    off the bones; rest lengths = drawn path lengths, no loads."""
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
    drawn = b.finalize()
    kinds = np.array([e.kind for e in drawn.elements])
    x = drape(drawn)
    rest = drawn.named_rest_lengths().copy()
    rest[kinds == STRING] = path_lengths(drawn, x)[kinds == STRING]
    return remodel(drawn, rest=rest, positions=x, extras={"_geometry": g})


def remodel(model: Model, rest=None, positions=None, loads=None, extras=None,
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


def with_loading(model: Model, loading, name: str | None = None) -> Model:
    """A copy of an unloaded network loaded by ``loading`` (a name from
    `LOADINGS` or (EE, DI, PI) newtons); ``extras['case']['loading']`` names it."""
    g = model.extras.get("_geometry") or SCHEMATIC
    lname = loading if isinstance(loading, str) else "EE{:g}-DI{:g}-PI{:g}".format(*loading)
    full = np.zeros((model.n_nodes, 3))
    full[: model.n_user_nodes] = loads_for(model, loading, g)
    c = dict(model.extras.get("case", {}), loading=lname)
    default = (f"winslow {c.get('variant', '')} {c.get('topology')} {c.get('insertion')} "
               f"{c.get('posture')} {lname}".replace("  ", " "))
    return remodel(model, loads=full, extras={"case": c}, name=name or default)

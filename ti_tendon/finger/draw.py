"""Fig. 3: which node joins which — the network drawn on the bones, dorsal and
side views — and its command line, ``python -m ti_tendon.finger``."""
from __future__ import annotations

import math

import numpy as np

from ..artifacts import pyplot, save_figure
from ..model import STRING
from .anatomy import BONE_RADIUS, BONES, DEFAULT_VARIANT, JOINTS, POSTURES
from .build import winslow
from .network import drape, finger, input_directions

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

def _draw_bones(ax, f, j: int) -> None:
    """The bones' silhouettes in the view whose vertical axis is coordinate ``j``."""
    for k, bone in enumerate(BONES):
        a, b = f.joints[JOINTS[k]], f.joints[JOINTS[k + 1]]
        o = _capsule_outline(a[[0, j]], b[[0, j]], BONE_RADIUS[bone])
        ax.fill(o[:, 0], o[:, 1], color="#efe6d2", ec="#b8a888", lw=1, zorder=k * 0.1)
        if j == 2:
            c = (a + b) / 2
            ax.text(c[0], c[2], bone, ha="center", va="center", fontsize=8,
                    color="#8a7a5a", zorder=1)


def _draw_strings(ax, model, x, j: int, near) -> None:
    """The strings along their draped paths ``x`` (N, 3), coloured by group."""
    for k, e in enumerate(model.elements):
        if e.kind != STRING or not near(e.name):
            continue
        pts = x[model.paths[k]]
        g = _group(e.name)
        ax.plot(pts[:, 0], pts[:, j], "--" if g == "transverse" else "-",
                color=_GROUP_COLORS[g], lw=2, zorder=3)
        if j == 1 and g in _LABELLED:
            p = pts[len(pts) // 2]
            ax.annotate(e.name, (p[0], p[1]), fontsize=6.5, color=_GROUP_COLORS[g],
                        xytext=(2, 3 if p[1] >= 0 else -10), textcoords="offset points",
                        zorder=5)


def _draw_nodes(ax, prox, dist, j: int, near) -> None:
    """The user nodes of ``prox`` (fixed: squares; plane-held: white), with an
    arrow to where the distal insertion (``dist``) moves C2 and L."""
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


def _draw_inputs(ax, model, j: int, near) -> None:
    """An arrow along each input's line of action."""
    for node, d in input_directions().items():
        if near(node):
            p = model.positions[model.node_index(node)]
            ax.annotate("", (p[0] + 12 * d[0], p[j] + 12 * d[j]), (p[0], p[j]),
                        arrowprops=dict(arrowstyle="-|>", color="#b5367a", lw=1.5),
                        zorder=6)


def _radial_half(name: str) -> bool:
    return not name.endswith("_u") and name != "PI_in" and name != "PI"


def draw_network(path, posture="extended", variant=DEFAULT_VARIANT) -> None:
    """Draw which node joins which: dorsal and side views of the network's start
    configuration on the bones (``with_transverse``, proximal insertion, of
    ``variant`` — for form-found variants the network settled under the tone; the
    optional transverse bands dashed; hollow circles and arrows show where the
    distal insertion moves the cross strings' insertion nodes).  PNG at ``path``."""
    from matplotlib.lines import Line2D

    plt = pyplot()

    prox = winslow(posture, "with_transverse", "proximal", variant=variant)
    dist = winslow(posture, "with_transverse", "distal", variant=variant)
    x = drape(prox)
    f = finger(posture)
    fig, axes = plt.subplots(2, 1, figsize=(11, 8.5), gridspec_kw={"height_ratios": [1.25, 1]})
    views = [(axes[0], 1, "dorsal view (x distal →, y radial ↑)"),
             (axes[1], 2, "side view from the radial side (x distal →, z dorsal ↑); "
                          "ulnar half not drawn")]
    for ax, j, title in views:
        near = _radial_half if j == 2 else (lambda name: True)
        _draw_bones(ax, f, j)
        _draw_strings(ax, prox, x, j, near)
        _draw_nodes(ax, prox, dist, j, near)
        _draw_inputs(ax, prox, j, near)
        if j == 1:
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
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    """``python -m ti_tendon.finger [--out PATH] [--posture extended|flexed]``:
    draw the network figure (default ``winslow_network.png`` in the current
    folder; the repository's ``docs/winslow_network.png`` is only rewritten
    when asked for with ``--out``).  A bad path or a usage mistake (an unknown
    option, a bad ``--posture``): one line on stderr, exit 2."""
    import argparse
    import sys

    from ..artifacts import check_output_file
    from ..errors import InputError

    class OneLineParser(argparse.ArgumentParser):
        """A usage mistake is one line on stderr and exit 2 (as `ti-tendon`'s)."""

        def error(self, message):
            message = " ".join(str(message).split())
            sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
            sys.exit(2)

    p = OneLineParser(prog="python -m ti_tendon.finger",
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


"""Figures of planar inference (paper Figs. 8 and 9), with matplotlib (Agg).

* `draw_network` — one planar network on an axis: each string a segment whose
  colour intensity is its tension relative to the panel's largest (slack
  strings faint and dotted), grounded nodes as squares, inputs as circles with
  their forces as arrows.
* `draw_presence` — the lattice at rest with each link's intensity its
  presence likelihood over the population (fraction of individuals in which it
  carries tension in at least one test).
* `fig_networks` / `fig_fitness` — the two figures of a run.
* `tension_colorbar` / `scale_bar` — the legend of a network panel: what a
  colour means in newtons, and a length in millimetres (panels have no axes).
"""
from __future__ import annotations

import numpy as np

from ..artifacts import pyplot, save_figure

TENSION_CMAP = "Reds"
_LOW = 0.25          # the faintest taut colour (0.25 of the colormap): slack is drawn apart


def _nice_length(span: float) -> float:
    """1, 2 or 5 × 10^k, about a fifth of ``span`` (mm)."""
    target = max(span, 1e-9) / 5
    k = np.floor(np.log10(target))
    return float(min((1, 2, 5, 10), key=lambda m: abs(m * 10 ** k - target)) * 10 ** k)


def scale_bar(ax, positions, length: float | None = None, color="k") -> float:
    """A horizontal bar of ``length`` mm (default: a round fifth of the drawing's
    width) labelled on its right, in the top margin's left corner (clear of the
    load arrows of both bundled targets).  Returns the length."""
    pos = np.asarray(positions, float)[:, :2]
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    span = hi - lo
    # a network hanging in a vertical line has no width (Fig. 11's side panel): use its height
    length = length or _nice_length(span[0] if span[0] > 1e-3 * span.max() else span.max())
    pad = 0.12 * max(span.max(), 1e-9)         # the margin `_frame` leaves
    x0, y = lo[0] - 0.6 * pad, hi[1] + 0.55 * pad
    ax.plot([x0, x0 + length], [y, y], "-", color=color, lw=2.0, solid_capstyle="butt",
            zorder=6)
    ax.text(x0 + length + 0.15 * pad, y, f"{length:g} mm", ha="left", va="center",
            fontsize=7, color=color, zorder=6)
    return length


def tension_colorbar(fig, axes, tension_max: float, cmap: str = TENSION_CMAP,
                     label: str = "tension (N)", **kw):
    """A colour bar for `draw_network`'s tension colours (0 … ``tension_max`` N)
    beside ``axes`` (one axis or a list), with the slack style named."""
    import matplotlib
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap, Normalize

    base = colormaps[cmap]
    shown = ListedColormap(base(_LOW + (1 - _LOW) * np.linspace(0, 1, 256)))
    sm = matplotlib.cm.ScalarMappable(Normalize(0, max(float(tension_max), 1e-12)), shown)
    cb = fig.colorbar(sm, ax=axes, **dict(dict(fraction=0.035, pad=0.02), **kw))
    cb.set_label(label + "\n(dotted grey: slack)", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return cb


def draw_network(ax, positions, ends, tension, *, fixed=(), inputs=(), forces=None,
                 tension_max=None, title=None, cmap=TENSION_CMAP, arrow_scale=None,
                 show_scale: bool = True):
    """Draw a planar string network (positions (N, 2|3) mm, ends (E, 2), tension (E,) N).

    Colour intensity and width grow with tension / ``tension_max`` (default the
    largest here; pass one value for panels that are compared and add
    `tension_colorbar`); slack strings are grey and dotted.  ``show_scale``
    draws a `scale_bar` in mm."""
    from matplotlib.collections import LineCollection
    from matplotlib import colormaps

    pos = np.asarray(positions, float)[:, :2]
    ends = np.asarray(ends, int)
    ten = np.asarray(tension, float)
    tmax = float(ten.max(initial=0.0)) if tension_max is None else float(tension_max)
    taut = ten > 0
    segs = pos[ends]
    if (~taut).any():
        ax.add_collection(LineCollection(segs[~taut], colors=[(0.75, 0.75, 0.75, 0.5)],
                                         linewidths=0.6, linestyles=":"))
    if taut.any():
        rel = np.clip(ten[taut] / max(tmax, 1e-12), 0, 1)
        colors = colormaps[cmap](_LOW + (1 - _LOW) * rel)
        ax.add_collection(LineCollection(segs[taut], colors=colors, linewidths=1.0 + 2.5 * rel))
    fixed = np.asarray(fixed, int)
    inputs = np.asarray(inputs, int)
    if fixed.size:
        ax.plot(pos[fixed, 0], pos[fixed, 1], "s", color="k", ms=6, zorder=5)
    if inputs.size:
        ax.plot(pos[inputs, 0], pos[inputs, 1], "o", color="tab:blue", ms=5, zorder=5)
        if forces is not None:
            f = np.asarray(forces, float)[:, :2]
            span = np.ptp(pos, axis=0).max()
            scale = arrow_scale or 0.12 * span / max(np.linalg.norm(f, axis=1).max(), 1e-12)
            for i, fi in zip(inputs, f):
                ax.annotate("", xy=pos[i] + fi * scale, xytext=pos[i],
                            arrowprops=dict(arrowstyle="->", color="tab:blue", lw=1.2))
    _frame(ax, pos, title)
    if show_scale:
        scale_bar(ax, pos)


def draw_presence(ax, positions, ends, presence, *, fixed=(), inputs=(), title=None,
                  cmap="Greens", show_scale: bool = True):
    """Draw the lattice at rest, each link's intensity = presence likelihood in [0, 1]."""
    from matplotlib.collections import LineCollection
    from matplotlib import colormaps

    pos = np.asarray(positions, float)[:, :2]
    p = np.clip(np.asarray(presence, float), 0, 1)
    order = np.argsort(p)                     # likely links drawn on top
    colors = colormaps[cmap](p[order])
    colors[:, 3] = 0.08 + 0.92 * p[order]
    ax.add_collection(LineCollection(pos[np.asarray(ends)[order]], colors=colors,
                                     linewidths=0.8 + 2.2 * p[order]))
    fixed, inputs = np.asarray(fixed, int), np.asarray(inputs, int)
    if fixed.size:
        ax.plot(pos[fixed, 0], pos[fixed, 1], "s", color="k", ms=6, zorder=5)
    if inputs.size:
        ax.plot(pos[inputs, 0], pos[inputs, 1], "o", color="tab:blue", ms=5, zorder=5)
    _frame(ax, pos, title)
    if show_scale:
        scale_bar(ax, pos)


def _frame(ax, pos, title):
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    pad = 0.12 * max((hi - lo).max(), 1e-9)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def fig_networks(path, *, target_result, target, lattice, panels, display_test, suptitle=""):
    """Best network after chosen numbers of tests beside the target (top row,
    tension as intensity, all under ``display_test``), and the population's
    link-presence likelihood after the same numbers of tests (bottom row).

    ``panels``: list of dicts {"n_tests", "result" (lattice `Result`, network 0),
    "presence" (L,), "fitness"}."""
    plt = pyplot()
    n = len(panels) + 1
    w, h = np.ptp(target.box, axis=0) + 0.24 * np.ptp(target.box, axis=0).max()
    row = 3.0 * h / w + 0.75                   # panel height for 3-inch-wide panels + title
    fig, axes = plt.subplots(2, n, figsize=(3.0 * n + 0.9, 2 * row + 0.4), squeeze=False,
                             layout="constrained")       # makes room for the colour bars
    m = target.model
    tmax = max([float(target_result.tension[0].max(initial=0))]
               + [float(p["result"].tension[0].max(initial=0)) for p in panels])
    lm = lattice.model
    for k, p in enumerate(panels):
        r = p["result"]
        draw_network(axes[0, k], r.positions[0], lm.ends, r.tension[0],
                     fixed=lattice.grounded_index, inputs=lattice.input_index,
                     forces=display_test, tension_max=tmax,
                     title=f"best after {p['n_tests']} test{'s' * (p['n_tests'] != 1)}\n"
                           f"fitness {p['fitness']:.4f}")
        draw_presence(axes[1, k], lm.positions, lm.ends, p["presence"],
                      fixed=lattice.grounded_index, inputs=lattice.input_index,
                      title=f"link presence, {p['n_tests']} test{'s' * (p['n_tests'] != 1)}")
    draw_network(axes[0, -1], target_result.positions[0], m.ends, target_result.tension[0],
                 fixed=target.grounded_index, inputs=target.input_index, forces=display_test,
                 tension_max=tmax, title="target")
    draw_network(axes[1, -1], m.positions, m.ends, np.ones(m.n_internal),
                 fixed=target.grounded_index, inputs=target.input_index, cmap="Greys",
                 title="target at rest")
    tension_colorbar(fig, list(axes[0]), tmax)
    _presence_colorbar(fig, list(axes[1]))
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def fig_fitness(path, history, test_marks, heldout=None, title=""):
    """Best fitness vs evaluations (history rows: generation, evaluations,
    n_tests, best), a marker at each new test (``test_marks``: evaluations and
    best fitness right after each test was added), and optionally the best
    model's held-out fitness 1 − ε after each test ((evaluations, value) pairs)."""
    plt = pyplot()
    h = np.asarray(history, float).reshape(-1, 4)
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(h[:, 1], h[:, 3], "-", color="tab:red", lw=1.2, label="best fitness (data so far)")
    marks = np.asarray(test_marks, float).reshape(-1, 2)
    ax.plot(marks[:, 0], marks[:, 1], "v", color="k", ms=5, label="new test on the target")
    if heldout is not None and len(heldout):
        ho = np.asarray(heldout, float).reshape(-1, 2)
        ax.plot(ho[:, 0], ho[:, 1], "o--", color="tab:blue", ms=4, lw=0.8,
                label="best model, 1 − held-out error")
    vals = [h[:, 3], marks[:, 1]] + ([ho[:, 1]] if heldout is not None and len(heldout) else [])
    vals = np.concatenate(vals)
    vals = vals[np.isfinite(vals)]
    # the start of a run can be far below: show from the lowest held-out value or the
    # 2nd percentile of the curve, whichever is lower, and never below 0
    lo = float(np.percentile(h[:, 3][np.isfinite(h[:, 3])], 2)) if vals.size else 0.0
    if heldout is not None and len(heldout):
        lo = min(lo, float(np.nanmin(ho[:, 1])))
    lo = max(lo, 0.0)
    ax.set_ylim(lo - 0.02 * (1 - lo), 1.0 + 0.01 * (1 - lo))
    ax.set_xlabel("evaluations (network simulations)")
    ax.set_ylabel("fitness")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def _presence_colorbar(fig, axes, cmap="Greens"):
    import matplotlib
    from matplotlib.colors import Normalize

    sm = matplotlib.cm.ScalarMappable(Normalize(0, 1), cmap)
    cb = fig.colorbar(sm, ax=axes, fraction=0.035, pad=0.02)
    cb.set_label("link presence\n(fraction of the population)", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return cb


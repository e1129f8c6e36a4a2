"""Figures of ``ti-tendon canonical``: a model beside its canonical form and the
target's, similarity per model, and the canonical forms by class."""
from __future__ import annotations

import numpy as np

from ..artifacts import pyplot, save_figure
from ..inference.canonical import SLACK_REL, roles, solve_tests
from ..inference.draw import draw_network


def _taut_tension(result) -> np.ndarray:
    """Tensions of network 0, zero where slack by the reduction's rule."""
    ten = np.array(result.tension[0], float)
    ten[ten <= SLACK_REL * ten.max(initial=0.0)] = 0.0
    return ten


def _draw_canonical(ax, m, result, tmax, display_test, title):
    """One network at equilibrium (``result``, network 0) with its junctions
    dotted; tensions at or below `SLACK_REL` × the largest are drawn slack (an
    unloaded dangling cluster carries residual-level tension, ~1e-10 N)."""
    inputs, grounded = roles(m)
    ii = [m.node_index(n) for n in inputs]
    gi = [m.node_index(n) for n in grounded]
    ten = _taut_tension(result)
    draw_network(ax, result.positions[0], m.ends, ten, fixed=gi, inputs=ii,
                 forces=display_test, tension_max=tmax)
    junc = [i for i in range(m.n_user_nodes) if i not in set(ii) | set(gi)]
    held = set(m.ends[ten > 0].ravel().tolist())   # on a taut string now
    shown = [i for i in junc if i in held]
    if shown:
        p = result.positions[0][shown]
        ax.plot(p[:, 0], p[:, 1], ".", color="0.25", ms=5, zorder=6)
    ax.set_title(title, fontsize=8)
    return junc


def fig_canonical(path, model, canon, tcanon, target, display_test, sim) -> None:
    """Three panels under ``display_test``: the model (a lattice: every taut link),
    its canonical form, and the target's canonical form, with the similarity."""
    plt = pyplot()
    nets = [model, canon, tcanon]
    solved = [solve_tests(m, roles(m)[0], np.asarray(display_test)[None], tol=1e-8) for m in nets]
    tmax = max(float(r.tension[0].max(initial=0)) for r in solved)
    box = np.ptp(target.box, axis=0)
    h = 3.2 * (box[1] + 0.24 * box.max()) / (box[0] + 0.24 * box.max()) + 0.8
    fig, axes = plt.subplots(1, 3, figsize=(9.6, h))
    taut = int((_taut_tension(solved[0]) > 0).sum())
    _draw_canonical(axes[0], model, solved[0], tmax, display_test,
                    f"model: {model.n_elements} strings, {taut} taut\nunder this test")
    j = _draw_canonical(axes[1], canon, solved[1], tmax, display_test, "")
    axes[1].set_title(f"canonical form: {canon.n_elements} strings,\n{len(j)} junctions; "
                      f"similarity {sim['score']:.2f}", fontsize=8)
    jt = _draw_canonical(axes[2], tcanon, solved[2], tmax, display_test, "")
    axes[2].set_title(f"target {target.name!r} (canonical): {tcanon.n_elements} strings,\n"
                      f"{len(jt)} junctions; {sim['matched']} matched, {sim['missing']} "
                      f"missing, {sim['extra']} extra", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def fig_similarity(path, groups: dict) -> None:
    """Per model, in the order given (e.g. the best model after 1..N tests):
    similarity to the target's canonical form and held-out reaction error,
    the points numbered by network class."""
    plt = pyplot()
    per = groups["models"]
    x = np.arange(1, len(per) + 1)
    sim = [m["similarity_to_target"] for m in per]
    err = [m["heldout_reaction_error"] for m in per]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * len(per) + 2.5), 3.6))
    ax.plot(x, sim, "o-", color="tab:green", label="similarity to the target (left)")
    for xi, si, m in zip(x, sim, per):
        ax.annotate(str(m["network_class"]), (xi, si), textcoords="offset points",
                    xytext=(0, 6), ha="center", fontsize=7, color="tab:green")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("topological similarity")
    ax2 = ax.twinx()
    ax2.plot(x, err, "s--", color="tab:red", ms=4,
             label="held-out max |ΔR|/|R_target| (right)")
    ax2.set_ylim(0, max(max(err) * 1.15, 1e-3))
    ax2.set_ylabel("held-out reaction error")
    ax.set_xticks(x)
    ax.set_xticklabels([m["model"] for m in per], rotation=35, ha="right", fontsize=7)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="upper right")
    ax.set_title(f"{groups['target']}: canonical forms vs the target's (numbers: network "
                 "class)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def fig_equivalent(path, groups: dict, target, display_test) -> None:
    """The canonical forms side by side, ordered by function class then network
    class, each at equilibrium under ``display_test`` (n_inputs, 3) with tension
    as colour intensity; the target's canonical form first."""
    plt = pyplot()
    canons = groups["_canonical"]
    per = groups["models"]
    order = sorted(range(len(canons)), key=lambda k: (per[k]["function_class"],
                                                       per[k]["network_class"], k))
    panels = [("target (canonical)", groups["_target_canonical"], None)] + [
        (per[k]["model"], canons[k], per[k]) for k in order]
    ncol = min(len(panels), 5)
    nrow = -(-len(panels) // ncol)
    box = np.ptp(target.box, axis=0)
    h = 3.0 * (box[1] + 0.24 * box.max()) / (box[0] + 0.24 * box.max()) + 0.9
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, h * nrow), squeeze=False)
    solved = []
    for _, m, _ in panels:
        inputs, _g = roles(m)
        solved.append(solve_tests(m, inputs, np.asarray(display_test)[None], tol=1e-8))
    tmax = max(float(r.tension[0].max(initial=0)) for r in solved)
    for ax in axes.flat:
        ax.axis("off")
    for k, ((label, m, info), r) in enumerate(zip(panels, solved)):
        ax = axes.flat[k]
        ax.axis("on")
        junc = _draw_canonical(ax, m, r, tmax, display_test, "")
        short = label if len(label) <= 34 else "…" + label[-33:]
        if info is None:
            title = f"{short}\n{m.n_elements} strings, {len(junc)} junctions"
        else:
            title = (f"{short}\nnetwork {info['network_class']} · function "
                     f"{info['function_class']} · {m.n_elements} strings\n"
                     f"similarity {info['similarity_to_target']:.2f} · held-out "
                     f"|ΔR|/|R| ≤ {info['heldout_reaction_error']:.3f}")
        ax.set_title(title, fontsize=7.5)
    fig.suptitle(f"{target.name}: canonical forms by function class (agree ≤ "
                 f"{groups['agree']:g} on {groups['n_heldout']} held-out tests) and network "
                 "class (similarity 1)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)

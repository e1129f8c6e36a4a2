"""The figures of the inference studies (out of the run code).

* `ga_figures` — ``ti-tendon infer``'s ``fig_networks.png`` (best network
  after chosen numbers of tests beside the target, and link presence) and
  ``fig_fitness.png`` (best fitness vs evaluations) — paper Figs. 8 and 9;
* `fig11` — ``ti-tendon explore``'s ``fig11_error.png``: mean ± SE of the
  objective error vs the number of tests for both arms — paper Fig. 11.

They draw with the helpers of `ti_tendon.inference.draw` (matplotlib, Agg) and
write atomically.
"""
from __future__ import annotations

import sys

import numpy as np

from .lattice import build_lattice


def ga_figures(out, target, lattice, tests, st, ga, best_rest, presence, counts, seed):
    """Figs. 8/9 of a planar GA run into folder ``out`` (see the module docstring)."""
    from .draw import fig_fitness, fig_networks
    from .fitness import responses

    display = tests[0]
    counts = [c for c in counts if 1 <= c <= len(best_rest)]
    if not counts:
        return
    rest = np.array([best_rest[c - 1] for c in counts])
    res = responses(lattice, rest, display[None], max_iter=20000, tol=1e-6)
    panels = []
    for j, c in enumerate(counts):
        panels.append({"n_tests": c, "presence": presence[c - 1], "fitness": st["best_fitness"][c - 1],
                       "result": _Sub(res, j)})
    tres = target.solve(display[None])
    if target.n_inputs == 1:
        force = f"force {np.round(display[0, :2], 3).tolist()} N"
    else:
        force = ("|forces| " + ", ".join(f"{n} {v:.2f}" for n, v in
                                         zip(target.inputs, np.linalg.norm(display, axis=1)))
                 + " N")
    fig_networks(out / "fig_networks.png", target_result=tres, target=target, lattice=lattice,
                 panels=panels, display_test=display,
                 suptitle=f"{target.name}: best lattice after k tests vs target "
                          f"(drawn under test 1, {force})")
    held = None
    if st["heldout_error"] and st["heldout_error"][0] is not None:
        held = [(e, 1.0 - h) for e, h in zip(st["evaluations"], st["heldout_error"])]
    fig_fitness(out / "fig_fitness.png", ga.history, st["marks"], held,
                title=f"{target.name}: best fitness vs evaluations ({len(best_rest)} tests, "
                      f"seed {seed})")


class _Sub:
    """Network j of a batched `Result`, seen as a batch of one (for drawing)."""

    def __init__(self, res, j):
        self.positions = res.positions[j:j + 1]
        self.tension = res.tension[j:j + 1]


def _runs_label(counts) -> str:
    """"n = 3 runs, ± SE", "n = 3 → 2 runs, ± SE" (runs per test count) or
    "n = 1 run" (no SE with one run)."""
    if not counts:
        return "no runs"
    lo, hi = min(counts), max(counts)
    n = f"{lo}" if lo == hi else f"{hi} → {lo}"
    unit = "run" if hi == 1 else "runs"
    return f"n = {n} {unit}" + (", ± SE" if lo > 1 else (", ± SE where n > 1" if hi > 1 else ""))


_ARM_COLOURS = {"random": "tab:blue", "disagreement": "tab:red", "intelligent": "tab:red",
                "committee": "tab:green", "coverage": "tab:purple"}
_ARM_LABELS = {"random": "random tests", "disagreement": "disagreement (EEA, the paper's)",
               "intelligent": "intelligent tests (EEA)", "committee": "committee (k models)",
               "coverage": "coverage-discounted disagreement"}


def arm_styles(arms) -> dict:
    """Line style per arm (test chooser): random dashed blue, the others solid."""
    extra = iter(["tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"])
    return {arm: dict(ls="--" if arm == "random" else "-",
                      color=_ARM_COLOURS.get(arm) or next(extra),
                      label=_ARM_LABELS.get(arm, arm)) for arm in arms}


def fig_score_error(path, summary: dict, records: dict) -> None:
    """The diagnosis: per chooser (one panel each), every diagnosed candidate's
    score against the best model's true error on it, both as ranks within its
    cycle (0 lowest, 1 highest), with the mean Spearman ρ over cycles in the
    title.  ``records``: {arm: [[cycle records] per run]}."""
    from ..artifacts import pyplot, save_figure

    plt = pyplot()

    arms = [a for a in records if any((r.get("diagnosis") or {}).get("score")
                                      for rr in records[a] for r in rr)]
    if not arms:
        return
    fig, axes = plt.subplots(1, len(arms), figsize=(3.6 * len(arms), 3.6), squeeze=False)
    styles = arm_styles(arms)
    for ax, arm in zip(axes[0], arms):
        xs, ys, rhos = [], [], []
        for rr in records[arm]:
            for r in rr:
                d = r.get("diagnosis") or {}
                if not d.get("score"):
                    continue
                sc, er = np.asarray(d["score"], float), np.asarray(d["true_error"], float)
                n = max(len(sc) - 1, 1)
                xs.append(np.argsort(np.argsort(sc, kind="stable"), kind="stable") / n)
                ys.append(np.argsort(np.argsort(er, kind="stable"), kind="stable") / n)
                if d.get("spearman") is not None:
                    rhos.append(d["spearman"])
        x, y = np.concatenate(xs), np.concatenate(ys)
        ax.hexbin(x, y, gridsize=20, cmap="Greys", mincnt=1)
        ax.plot([0, 1], [0, 1], color=styles[arm]["color"], lw=1)
        rho = np.mean(rhos) if rhos else float("nan")
        ax.set_title(f"{arm}: mean Spearman ρ = {rho:+.2f}\n({len(rhos)} choices)",
                     fontsize=9)
        ax.set_xlabel("chooser's score (rank in its cycle)", fontsize=8)
        ax.set_ylabel("best model's true error (rank)", fontsize=8)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
    fig.suptitle(f"{summary['target']}: does the score point at the error?", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def fig11(path, summary: dict, target: Target | None = None) -> None:
    """Mean ± SE of the objective error vs number of tests, both arms (paper
    Fig. 11); with ``target``, a side panel draws the target and the best
    intelligent model (the paper's inset) under the same test."""
    from ..artifacts import pyplot, save_figure

    plt = pyplot()

    best = summary.get("best_intelligent")
    side = target is not None and best is not None
    fig = plt.figure(figsize=(10.0 if side else 7.0, 5.6))
    gs = fig.add_gridspec(2, 2 if side else 1, width_ratios=[2.4, 1] if side else [1])
    ax = fig.add_subplot(gs[:, 0])
    styles = arm_styles(summary["mean"])
    for arm, st in styles.items():
        m = np.array([np.nan if v is None else v for v in summary["mean"][arm]], float)
        s = np.array([np.nan if v is None else v for v in summary["se"][arm]], float)
        x = np.arange(1, len(m) + 1)
        counts = [sum(len(r) > k for r in summary["arms"][arm]["error"]) for k in range(len(m))]
        counts = [c for c in counts if c]
        label = f"{st['label']}, {_runs_label(counts)}"
        ax.plot(x, m, marker="o", ms=3, **{**st, "label": label})
        if np.isfinite(s).any():                 # an SE needs two runs or more
            ax.fill_between(x, m - s, m + s, color=st["color"], alpha=0.18, lw=0)
        hm = (summary.get("heldout_mean_error") or {}).get("mean", {}).get(arm)
        if hm:
            ax.plot(x, [np.nan if v is None else v for v in hm], ls=":", lw=1.2,
                    color=st["color"], label="  its mean over the held-out tests")
    pv = summary.get("p_values") or []
    sig = [k + 1 for k, p in enumerate(pv) if p is not None and p < 0.05]
    if sig:
        top = np.nanmax([np.nan if v is None else v for a in summary["mean"]
                         for v in summary["mean"][a]])
        ax.plot(sig, [top * 1.05] * len(sig), "k*", ms=7,
                label="p < 0.05 (Welch, one-sided)")
    ax.set_xlabel("number of tests on the target")
    ax.set_ylabel("objective error (max over held-out tests)")
    most = max((len(r) for a in summary["arms"].values() for r in [a["error"]]), default=0)
    ax.set_title(f"{summary['target']}: test choosers vs random tests "
                 + ("(mean ± SE over runs)" if most > 1 else "(one run per arm)"), fontsize=10)
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    # below the axes: inside it hid the significance stars and the early curves
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8,
              frameon=False)
    if side:
        try:
            _side(fig, gs, target, best, (summary.get("config") or {}).get("test_space",
                                                                          "declared"))
        except Exception as exc:   # noqa: BLE001 — the side panel is decoration
            print(f"ti-tendon explore: no network panel ({exc})", file=sys.stderr)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def _side(fig, gs, target, best, space: str = "declared") -> None:
    from .draw import draw_network
    from ..solver import solve

    lattice = build_lattice(target)
    rest = np.asarray(best["rest"], float)
    test = target.random_tests(np.random.default_rng(0), 1, space)   # the run's test space
    tres = target.solve(test)
    ax_t = fig.add_subplot(gs[0, 1])
    draw_network(ax_t, tres.positions[0], target.model.ends, tres.tension_internal[0],
                 fixed=target.grounded_index, inputs=target.input_index, forces=test[0],
                 title="target")
    res = solve(lattice.model, rest_length=rest[None], loads=lattice.loads(test), tol=1e-6,
                max_iter=20000)
    ax_b = fig.add_subplot(gs[1, 1])
    draw_network(ax_b, res.positions[0], lattice.model.ends, res.tension_internal[0],
                 fixed=lattice.grounded_index, inputs=lattice.input_index, forces=test[0],
                 title=f"best EEA model (run {best['run']}, {best['n_tests']} tests, "
                       f"error {best['error']:.2f})")
    for a in (ax_t, ax_b):
        a.title.set_fontsize(8)

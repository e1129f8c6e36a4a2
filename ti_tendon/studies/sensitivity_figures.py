"""Figures of the sensitivity study: Fig. 6 (tension per element across the
networks), Fig. 7 (slip ratios), the changes and slip ratios of every variant."""
from __future__ import annotations

import numpy as np

from .. import finger
from ..artifacts import pyplot, save_figure
from .sensitivity_statistics import LEE_2008_TERMINAL_TO_CENTRAL, PAPER

NETWORK_STYLE = {("without_transverse", "proximal"): ("#4c72b0", "without transverse, proximal"),
                 ("without_transverse", "distal"): ("#9ab6e0", "without transverse, distal"),
                 ("with_transverse", "proximal"): ("#c44e52", "with transverse, proximal"),
                 ("with_transverse", "distal"): ("#eba0a2", "with transverse, distal")}


def _png(fig, path) -> None:
    save_figure(fig, path, dpi=110)
    pyplot().close(fig)


SLACK_TENSION = 1e-6   # N: at or below this a present string counts as slack
ZERO_BAR = 1 / 200     # a mean change below this share of its axis is drawn as a ≈ 0 marker


FIG6_KEY = ("EE: extrinsic extensor tendon (input).  DI / PI: dorsal / palmar interosseous "
            "tendon (inputs; the bar is DI, PI mirrors it on the ulnar side).  (r/u): radial "
            "element, its ulnar (u) mirror not drawn.  Cross strings: offshoot (extensor → "
            "lateral band), diagonal (interosseous → central band); transverse: the optional "
            "band.  Slips insert on the middle (proximal slip) and distal (terminal slip) "
            "phalanx.")


def fig6(table: dict, postures, path, title: str = "") -> None:
    """Tension per element across the four networks, per posture and loading;
    one y-scale for every panel; slack (present, no tension) and absent
    (the transverse band without it) drawn differently."""
    plt = pyplot()
    from matplotlib.lines import Line2D
    elements = [e for e in finger.string_names(True) if not e.endswith("_u") and e != "PI"]
    label = lambda e: e.replace("_r", " (r/u)") if e.endswith("_r") else (
        "DI / PI" if e == "DI" else e)
    fig, axes = plt.subplots(len(postures), 3, figsize=(16, 3.6 * len(postures) + 0.9),
                             squeeze=False, sharey=True)
    w = 0.2
    for i, posture in enumerate(postures):
        for j, loading in enumerate(finger.LOADINGS):
            ax = axes[i, j]
            for k, ((topo, ins), (color, lab)) in enumerate(NETWORK_STYLE.items()):
                t = table.get((topo, ins, posture, loading))
                if t is None:
                    continue
                xs = np.arange(len(elements)) + (k - 1.5) * w
                y = np.array([t.get(e, np.nan) for e in elements])
                ax.bar(xs, np.nan_to_num(y), w, color=color, label=lab)
                absent = np.isnan(y)
                slack = ~absent & (y <= SLACK_TENSION)
                ax.plot(xs[absent], np.zeros(absent.sum()), "x", color="#777", ms=5, mew=1.2)
                ax.plot(xs[slack], np.zeros(slack.sum()), "o", mfc="white", mec=color,
                        ms=5, mew=1.5)
            ax.set_xticks(np.arange(len(elements)))
            ax.set_xticklabels([label(e) for e in elements], rotation=55, ha="right",
                               fontsize=8)
            ax.set_title(f"{posture}, {loading} loading", fontsize=10)
            ax.grid(axis="y", alpha=0.3)
            if j == 0:
                ax.set_ylabel("tension (N)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += [Line2D([], [], ls="none", marker="o", mfc="white", mec="#444", ms=5, mew=1.5),
                Line2D([], [], ls="none", marker="x", color="#777", ms=5, mew=1.2)]
    labels += ["slack (present, 0 N)", "absent (no transverse band)"]
    fig.legend(handles, labels, fontsize=8, loc="upper center", ncol=6,
               bbox_to_anchor=(0.5, 0.955))
    fig.suptitle("Fig. 6 — tension per element across the four networks "
                 f"(ulnar elements mirror the radial ones){title}", fontsize=11)
    import textwrap
    fig.text(0.5, 0.008, "\n".join(textwrap.wrap(FIG6_KEY, 170)), ha="center", va="bottom",
             fontsize=8)
    fig.tight_layout(rect=(0, 0.055, 1, 0.93))
    _png(fig, path)


RATIO_TICKS = (0.2, 0.5, 1, 2, 5, 10, 20)


def _ratio_axis(ax, lo: float, hi: float) -> None:
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator
    ax.set_yscale("log")
    ax.set_ylim(min(0.4, lo / 1.3), max(2.5, hi * 1.3))
    ax.yaxis.set_major_locator(FixedLocator(RATIO_TICKS))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_locator(NullLocator())



def _slip_axes(ax, loadings, title, first: bool) -> None:
    """The loading axis, title and grid of a slip-ratio panel (Fig. 7 and the
    variants' figure); the y label on the first panel of a row."""
    ax.set_xticks(range(len(loadings)))
    ax.set_xticklabels(loadings)
    ax.set_xlabel("loading")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if first:
        ax.set_ylabel("proximal slip / terminal slip tension ratio (log scale)")

def fig7(summary_cases: list, postures, path, title: str = "") -> None:
    """Proximal/terminal slip tension ratio per loading and posture, four networks."""
    plt = pyplot()
    loadings = list(finger.LOADINGS)
    ratios = [c["ratio"] for c in summary_cases if c.get("ratio")]
    lo, hi = min(ratios + [1.0]), max(ratios + [1.0])
    fig, axes = plt.subplots(1, len(postures), figsize=(5.5 * len(postures), 4.4),
                             squeeze=False, sharey=True)
    for i, posture in enumerate(postures):
        ax = axes[0, i]
        for k, ((topo, ins), (color, lab)) in enumerate(NETWORK_STYLE.items()):
            xs, ys = [], []
            for j, loading in enumerate(loadings):
                for c in summary_cases:
                    if (c["topology"], c["insertion"], c["posture"], c["loading"]) == (
                            topo, ins, posture, loading) and c.get("ratio"):
                        xs.append(j + (k - 1.5) * 0.12)
                        ys.append(c["ratio"])
            ax.plot(xs, ys, "o", color=color, ms=8, mec="k", label=lab)
        ax.axhline(1.0, color="k", lw=1, ls="--")
        _ratio_axis(ax, lo, hi)
        top = ax.get_ylim()[1] / 1.12
        for k, (topo, ins) in enumerate(NETWORK_STYLE):
            for j, loading in enumerate(loadings):
                for c in summary_cases:
                    if (c["topology"], c["insertion"], c["posture"], c["loading"]) == (
                            topo, ins, posture, loading) and not c.get("ratio"):
                        ax.plot(j + (k - 1.5) * 0.12, top, "^", color=NETWORK_STYLE[(topo, ins)][0],
                                ms=8, mec="k", label="terminal slip slack (ratio ∞)"
                                if "∞" not in " ".join(ax.get_legend_handles_labels()[1])
                                else None)
        _slip_axes(ax, loadings, posture, first=i == 0)
    axes[0, -1].legend(fontsize=8)
    fig.suptitle(f"Fig. 7 — slip tension ratio (1 = equal){title}", fontsize=11)
    fig.tight_layout()
    _png(fig, path)


def fig_changes(variants: dict, postures, path) -> None:
    """The change-in-tension statistics (floor_1N relative, %, and absolute, N) of
    every variant beside the paper's values: bars mean ± SD; beside each bar its
    median (◆) and quartiles (thin line), since the data are skewed; a bar too
    small to see (mean below `ZERO_BAR` of the axis) is marked by an open circle
    on the axis, so zero does not look like missing."""
    plt = pyplot()
    from matplotlib.lines import Line2D
    names = list(variants)
    colors = plt.get_cmap("tab10")(np.arange(len(names)))
    groups = [(f, p) for f in ("topology", "insertion") for p in postures]
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.6))
    what = {"topology": "adding the band", "insertion": "distal insertion"}
    for ax, kind, unit in zip(axes, ("relative", "absolute"), ("%", "N")):
        w = 0.8 / (len(names) + 1)
        # a bar below 1/200 of the axis cannot be seen: marked as ≈ 0 instead
        tops = [variants[v]["changes"][f][p][f"{kind}_mean"]
                + np.nan_to_num(variants[v]["changes"][f][p][f"{kind}_sd"])
                for f, p in groups for v in names]
        tops += [(pp[0] + pp[1]) if unit == "%" else (pp[2] + pp[3])
                 for f, p in groups if (pp := PAPER[f].get(p))]
        tiny = ZERO_BAR * max([t for t in tops if np.isfinite(t)] + [1e-12])
        for gi, (f, p) in enumerate(groups):
            for k, v in enumerate(names):
                s = variants[v]["changes"][f][p]
                x = gi + (k - len(names) / 2) * w
                mean = s[f"{kind}_mean"]
                ax.bar(x, mean, w, yerr=s[f"{kind}_sd"], color=colors[k], capsize=2,
                       ecolor="#555", label=v if gi == 0 else None)
                if np.isfinite(mean) and abs(mean) < tiny:
                    # |Δ| ≥ 0, so a mean this small means every change is about 0:
                    # the marker says so (median and quartiles are as small)
                    ax.plot(x, 0, "o", mfc="white", mec=colors[k], mew=1.6, ms=6,
                            clip_on=False, zorder=5)
                    continue
                med, q1, q3 = (s.get(f"{kind}_median"), s.get(f"{kind}_q1"),
                               s.get(f"{kind}_q3"))
                if med is not None and np.isfinite(med):
                    xm = x + 0.3 * w
                    if q1 is not None and q3 is not None and np.isfinite(q1) and np.isfinite(q3):
                        ax.plot([xm, xm], [q1, q3], "-", color="k", lw=1, zorder=4)
                    ax.plot(xm, med, "D", color="k", mfc=colors[k], ms=3.5, mew=0.6, zorder=5)
            pp = PAPER[f].get(p)
            if pp:
                m, sd = (pp[0], pp[1]) if unit == "%" else (pp[2], pp[3])
                ax.bar(gi + (len(names) / 2) * w, m, w, yerr=sd, color="white", ec="k",
                       hatch="//", capsize=2, label="paper (mean ± SD)" if gi == 0 else None)
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([f"{what[f]}\n{p}" for f, p in groups], fontsize=9)
        ax.set_ylabel(f"change in element tension ({unit})")
        ax.set_ylim(bottom=0)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("relative (|Δ| / T0, T0 ≥ 1 N), %", fontsize=10)
    axes[1].set_title("absolute (|Δ|), N", fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    handles += [Line2D([], [], ls="-", marker="D", color="k", mfc="#bbb", ms=4, lw=1),
                Line2D([], [], ls="none", marker="o", mfc="white", mec="#444", ms=6, mew=1.6)]
    labels += ["median ◆ and quartiles (line), beside each bar",
               "mean ≈ 0 (below 1/200 of the axis: no change)"]
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=5,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle("Change in element tension: every variant beside the paper (§III); "
                 "bars mean ± SD", fontsize=11)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    _png(fig, path)


def fig_variant_ratios(variants: dict, postures, path) -> None:
    """Slip ratio ranges (four networks) per variant, posture and loading."""
    plt = pyplot()
    names = list(variants)
    colors = plt.get_cmap("tab10")(np.arange(len(names)))
    loadings = list(finger.LOADINGS)
    fig, axes = plt.subplots(1, len(postures), figsize=(6.5 * len(postures), 4.6),
                             squeeze=False, sharey=True)
    allr = [r for v in variants.values() for p in postures for ld in loadings
            for r in v["slip_ratio"][p][ld] if r]
    for i, p in enumerate(postures):
        ax = axes[0, i]
        for k, v in enumerate(names):
            for j, ld in enumerate(loadings):
                rs = [r for r in variants[v]["slip_ratio"][p][ld] if r]
                x = j + (k - (len(names) - 1) / 2) * 0.14
                if rs:
                    ax.plot([x, x], [min(rs), max(rs)], "-", color=colors[k], lw=3,
                            label=v if j == 0 else None)
                    ax.plot([x] * len(rs), rs, "o", color=colors[k], ms=4, mec="k", mew=0.5)
        ax.axhline(1.0, color="k", lw=1, ls="--")
        # Lee et al. measured terminal : central ≈ 1.7; on this proximal (= central
        # slip) / terminal axis that is 1 / 1.7
        ax.axhline(1 / LEE_2008_TERMINAL_TO_CENTRAL, color="#2a2", lw=1, ls=":",
                   label=(f"Lee et al. 2008: proximal (central) / terminal ≈ 1 / "
                          f"{LEE_2008_TERMINAL_TO_CENTRAL:g} ≈ "
                          f"{1 / LEE_2008_TERMINAL_TO_CENTRAL:.2f}") if i == 0 else None)
        _ratio_axis(ax, min(allr + [1.0]), max(allr + [1.0]))
        top = ax.get_ylim()[1] / 1.12
        for k, v in enumerate(names):
            for j, ld in enumerate(loadings):
                n_slack = sum(r is None for r in variants[v]["slip_ratio"][p][ld])
                if n_slack:
                    x = j + (k - (len(names) - 1) / 2) * 0.14
                    ax.plot(x, top, "^", color=colors[k], ms=7, mec="k", mew=0.5)
                    ax.annotate(f"{n_slack}×∞", (x, top), xytext=(0, -13),
                                textcoords="offset points", ha="center", fontsize=7)
        _slip_axes(ax, loadings, p, first=i == 0)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=4,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle("Slip tension ratio in every variant (bar: range over the four networks; "
                 "▲ n×∞: n networks with a slack terminal slip)",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0.13, 1, 1))
    _png(fig, path)

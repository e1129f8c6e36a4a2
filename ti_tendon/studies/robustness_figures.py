"""Figure and recording of the robustness study: the distributions over the
sampled fingers (``fig_robustness.png``) and one sample per step of the Rerun
``sample`` timeline (``robustness.rrd``)."""
from __future__ import annotations

import math

import numpy as np

from ..artifacts import pyplot, save_figure
from .sensitivity_statistics import LEE_2008_TERMINAL_TO_CENTRAL, PAPER, ratio_extremes


def _dots(ax, k: int, vals, color) -> None:
    """One row of dots (one per sample) at height ``k``, jittered reproducibly."""
    jitter = np.random.default_rng(k).uniform(-0.15, 0.15, len(vals))
    ax.plot(vals, k + jitter, "o", color=color, ms=4, alpha=0.7)


def _rows(ax, variants, labelled: bool) -> None:
    ax.set_yticks(range(len(variants)))
    ax.set_yticklabels(variants if labelled else [""] * len(variants), fontsize=8)


def _converged(samples, v):
    return [s["variants"][v] for s in samples if s["variants"][v]["all_converged"]]


def _change_panels(axes, samples, variants, colors) -> None:
    """Mean relative and absolute changes per factor and posture, paper marked."""
    panels = [(f, p, key) for key in ("relative_mean", "absolute_mean")
              for f in ("topology", "insertion") for p in ("extended", "flexed")]
    what = {"topology": "adding the band", "insertion": "distal insertion"}
    for n, (ax, (f, p, key)) in enumerate(zip(axes[:2].ravel(), panels)):
        for k, v in enumerate(variants):
            vals = [st["changes"][f][p][key] for st in _converged(samples, v)]
            vals = [x for x in vals if x is not None and math.isfinite(x)]
            _dots(ax, k, vals, colors[k])
            if vals:
                ax.plot([np.median(vals)] * 2, [k - 0.3, k + 0.3], "-", color="k", lw=1.5)
        pp = PAPER[f][p]
        ax.axvline(pp[0] if key == "relative_mean" else pp[2], color="#d62728", ls="--",
                   lw=1.5, label="paper")
        _rows(ax, variants, n % 4 == 0)
        ax.set_xlabel(f"mean change ({'%' if key == 'relative_mean' else 'N'})", fontsize=8)
        ax.set_title(f"{what[f]}, {p}", fontsize=9)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)


RATIO_TICKS = [0.2, 0.5, 1, 2, 5, 10, 20, 50, 100]   # then decades up to the largest ratio


def _ratio_panels(axes, samples, variants, colors) -> None:
    """Flexed, extensor loading: the smallest and largest proximal / terminal slip
    tension ratio of the four networks.  A slack terminal slip (ratio ∞) is drawn
    off-scale, as a ▶ in its own column right of the axis break, labelled ∞."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    per_panel = []
    for j in range(2):
        rows = []
        for v in variants:
            vals = []
            for st in _converged(samples, v):
                lo, hi = ratio_extremes(st["slip_ratio"]["flexed"]["extensor"])
                vals.append(lo if j == 0 else hi)
            rows.append(vals)
        per_panel.append(rows)
    finite = [x for rows in per_panel for vals in rows for x in vals
              if x is not None and math.isfinite(x)]
    top = max(finite + [20.0])
    x_inf = 10 ** (math.log10(top) + 0.45)     # the ∞ column, off the scale
    x_break = 10 ** (math.log10(top) + 0.2)
    decades = [10.0 ** k for k in range(3, int(math.floor(math.log10(top))) + 1)]
    base = RATIO_TICKS if not decades else [1, 10, 100]   # a wide axis: fewer ticks
    ticks = [t for t in base if t <= top * 1.05] + decades + [x_inf]

    def label(x, _):
        if abs(x - x_inf) < 1e-9 * x_inf:
            return "∞"
        return f"$10^{{{round(math.log10(x))}}}$" if x >= 1000 else f"{x:g}"

    for j, (ax, which) in enumerate(zip(axes, ("smallest", "largest"))):
        n_inf = 0
        for k, vals in enumerate(per_panel[j]):
            fin = [x for x in vals if x is not None and math.isfinite(x)]
            inf = len(vals) - len(fin)
            _dots(ax, k, fin, colors[k])
            if inf:
                n_inf += inf
                jitter = np.random.default_rng(100 + k).uniform(-0.15, 0.15, inf)
                ax.plot([x_inf] * inf, k + jitter, ">", color=colors[k], ms=5, mec="k",
                        mew=0.4, alpha=0.8, clip_on=False)
        ax.axvline(1.0, color="#d62728", ls="--", lw=1.5,
                   label="1 (paper: ratios on both sides)")
        ax.axvline(x_break, color="#999", lw=0.8, ls="-")
        ax.set_xscale("log")
        ax.set_xlim(min([0.4] + [x / 1.3 for x in finite]), x_inf * 1.5)
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_major_formatter(FuncFormatter(label))
        ax.xaxis.set_minor_locator(NullLocator())
        _rows(ax, variants, j == 0)
        ax.set_title(f"{which} proximal / terminal slip tension ratio\n"
                     "of the 4 networks (flexed, extensor loading)", fontsize=9)
        ax.set_xlabel("proximal / terminal slip tension ratio (log)\n"
                      "▶ at ∞: slack terminal slip, off the scale", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)


def _check_panels(axes, samples, variants, colors) -> None:
    """The validity checks: Lee et al.'s slip ratio, the palmar shift at the PIP."""
    ax = axes[0]
    for k, v in enumerate(variants):
        vals = [st["checks"]["terminal_to_central_mean"] for st in _converged(samples, v)
                if st["checks"]["terminal_to_central_mean"] is not None]
        _dots(ax, k, vals, colors[k])
    ax.axvline(LEE_2008_TERMINAL_TO_CENTRAL, color="#2a2", ls=":", lw=1.5,
               label=f"Lee et al. 2008: terminal / central ≈ {LEE_2008_TERMINAL_TO_CENTRAL:g}")
    _rows(ax, variants, False)
    ax.set_title("validity: terminal / central (proximal) slip\ntension ratio, mean of "
                 "the cases", fontsize=9)
    ax.set_xlabel("terminal / central (proximal) slip tension ratio", fontsize=8)
    ax.set_xlim(left=0)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    for k, v in enumerate(variants):
        _dots(ax, k, [st["checks"]["palmar_shift_deg"]["mean"]
                      for st in _converged(samples, v)], colors[k])
    ax.axvline(0.0, color="k", lw=1)
    _rows(ax, variants, False)
    ax.set_title("validity: palmar shift of the lateral band\nat the PIP", fontsize=9)
    ax.set_xlabel("flexed − extended angle from dorsal (°; > 0 palmar)", fontsize=8)
    ax.grid(alpha=0.3)


def fig_robustness(samples: list, variants, path) -> None:
    """Distributions over samples of the statistics, per variant, with the
    paper's values marked."""
    plt = pyplot()
    colors = plt.get_cmap("tab10")(np.arange(len(variants)))
    fig, axes = plt.subplots(3, 4, figsize=(17, 10.5))
    _change_panels(axes, samples, variants, colors)
    _ratio_panels(axes[2, :2], samples, variants, colors)
    _check_panels(axes[2, 2:], samples, variants, colors)
    fig.suptitle(f"Robustness over {len(samples)} sampled fingers: each dot one finger "
                 "(black bar: median), red dashed: the paper's value", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def new_recording(path):
    """The study's Rerun recording at ``path``, with its blueprint."""
    import rerun.blueprint as rrb

    from ..recording import new_recording as recording, tension_views

    rec = recording("ti-tendon robustness", path, blueprint=False)
    rec.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin="/", contents="/network/**",
                                         name="finger"),
                       rrb.Vertical(rrb.TextDocumentView(origin="/sample", name="sample"),
                                    rrb.TimeSeriesView(origin="/stats",
                                                       name="relative mean change (%)"),
                                    # per-element tension of the with-band, proximal
                                    # network across samples, and the colour legend
                                    *tension_views("network/with_transverse/proximal",
                                                   "tension, with band, proximal (N)")),
                       column_shares=[3, 1]),
        rrb.TimePanel(timeline="sample"), collapse_panels=True))
    return rec


def log_samples(rec, samples_chunk, views, variant: str, tension_max: float) -> None:
    """One step of the ``sample`` timeline per sample: ``variant``'s flexed,
    extensor-loaded networks, its parameters and its relative mean changes."""
    import rerun as rr
    from ..recording import log_network

    for k, s in enumerate(samples_chunk):
        rec.set_time("sample", sequence=s["index"])
        for cases, models, view in views[(variant, k)]:
            for b, c in enumerate(cases):
                if c["posture"] == "flexed" and c["loading"] == "extensor":
                    log_network(rec, view, b, tension_max=tension_max,
                                prefix=f"network/{c['topology']}/{c['insertion']}")
        st = s["variants"][variant]
        text = (f"**sample {s['index']}**, variant {variant} (flexed, extensor loading)\n\n"
                + "\n".join(f"- {k}: {v:.3g}" for k, v in s["parameters"].items()))
        rec.log("sample", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))
        for f in ("topology", "insertion"):
            for p in ("extended", "flexed"):
                val = st["changes"][f][p]["relative_mean"]
                if val is not None and math.isfinite(val):
                    rec.log(f"stats/{f}_{p}_relative_mean", rr.Scalars(float(val)))

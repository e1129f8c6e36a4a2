"""The study figures say what they show (issue 21): zero bars marked, medians and
quartiles beside mean ± SD, Lee et al.'s ratio labelled on the axis it is drawn
on with the legend off the data, ∞ slip ratios drawn off-scale and labelled ∞,
Fig. 6's abbreviations defined.  Synthetic summaries, no solve: the figures'
functions are given the figure-saving step's figure."""
from __future__ import annotations

import numpy as np
import pytest

from ti_tendon.studies import robustness_figures, sensitivity_figures
from ti_tendon.studies.sensitivity_statistics import LEE_2008_TERMINAL_TO_CENTRAL

POSTURES = ["extended", "flexed"]
LOADINGS = ["extensor", "interosseous", "full"]


@pytest.fixture
def captured(monkeypatch):
    """The figures the study functions save (not written, kept open)."""
    figs = []
    monkeypatch.setattr(sensitivity_figures, "_png", lambda fig, path: figs.append(fig))
    monkeypatch.setattr(robustness_figures, "save_figure",
                        lambda fig, path, dpi=100: figs.append(fig))
    monkeypatch.setattr(robustness_figures, "pyplot", _no_close(robustness_figures.pyplot))
    yield figs
    import matplotlib.pyplot as plt
    for f in figs:
        plt.close(f)


def _no_close(pyplot):
    class Keep:
        def __getattr__(self, name):
            return (lambda *a, **k: None) if name == "close" else getattr(pyplot(), name)
    return lambda: Keep()


def _stats(rel, abs_, med=None):
    med = rel / 2 if med is None else med
    return {"relative_mean": rel, "relative_sd": rel / 3, "absolute_mean": abs_,
            "absolute_sd": abs_ / 3, "relative_median": med, "absolute_median": abs_ / 2,
            "relative_q1": med / 2, "relative_q3": med * 1.5, "absolute_q1": abs_ / 4,
            "absolute_q3": abs_ * 0.75}


def _variant(zero_topology: bool, ratios):
    topo = _stats(0.0, 0.0) if zero_topology else _stats(20.0, 3.0)
    return {"changes": {"topology": {p: topo for p in POSTURES},
                        "insertion": {p: _stats(40.0, 10.0) for p in POSTURES}},
            "slip_ratio": {p: {ld: list(ratios) for ld in LOADINGS} for p in POSTURES}}


def test_fig_changes_marks_zero_bars_and_draws_medians_and_quartiles(captured):
    variants = {"a": _variant(True, [2, 3, 4, 5]), "b": _variant(False, [2, 3, 4, 5])}
    sensitivity_figures.fig_changes(variants, POSTURES, "unused.png")
    fig = captured[0]
    ax = fig.axes[0]
    zero = [ln for ln in ax.lines if ln.get_marker() == "o"]
    # variant a's two topology bars (extended, flexed) are 0: one open circle each
    assert len(zero) == 2 and all(np.allclose(ln.get_ydata(), 0) for ln in zero)
    medians = [ln for ln in ax.lines if ln.get_marker() == "D"]
    assert len(medians) == 4 + 2          # b's 4 groups, a's 2 insertion groups
    assert sorted(float(ln.get_ydata()[0]) for ln in medians) == [10, 10, 20, 20, 20, 20]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("median" in t and "quartiles" in t for t in labels)


def test_fig_variant_ratios_labels_lee_on_the_proximal_over_terminal_axis(captured):
    variants = {"a": _variant(False, [2, 3, 4, None]), "b": _variant(False, [1.5, 2, 8, 9])}
    sensitivity_figures.fig_variant_ratios(variants, POSTURES, "unused.png")
    fig = captured[0]
    lee = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == ":"]
    assert len(lee) == 1
    assert lee[0].get_ydata()[0] == pytest.approx(1 / LEE_2008_TERMINAL_TO_CENTRAL)
    label = lee[0].get_label()
    assert "proximal (central) / terminal" in label and "0.59" in label
    assert "terminal : central" not in label
    # the legend is the figure's, below every panel: it covers no data
    fig.canvas.draw()
    legend_top = fig.legends[0].get_window_extent().y1
    assert all(legend_top <= ax.get_window_extent().y0 for ax in fig.axes)


def _sample(lo_ratios):
    return {"variants": {"v": {
        "all_converged": True,
        "changes": {f: {p: {"relative_mean": 10.0, "absolute_mean": 1.0} for p in POSTURES}
                    for f in ("topology", "insertion")},
        "slip_ratio": {"flexed": {"extensor": lo_ratios}},
        "checks": {"terminal_to_central_mean": 0.4, "palmar_shift_deg": {"mean": 50.0}}}}}


def test_fig_robustness_draws_infinity_off_scale_and_names_the_ratio_alike(captured):
    samples = [_sample([2.0, 3.0, 4.0, 5.0]), _sample([1.5, 30.0, None, 4.0]),
               _sample([None, None, None, None])]
    robustness_figures.fig_robustness(samples, ["v"], "unused.png")
    fig = captured[0]
    fig.canvas.draw()
    ax_lo, ax_hi = fig.axes[8], fig.axes[9]     # row 3: smallest, largest ratio
    for ax, n_inf in ((ax_lo, 1), (ax_hi, 2)):
        inf = [ln for ln in ax.lines if ln.get_marker() == ">"]
        xs = np.concatenate([ln.get_xdata() for ln in inf])
        assert len(xs) == n_inf
        finite = np.concatenate([ln.get_xdata() for ln in ax.lines if ln.get_marker() == "o"])
        assert xs.min() > 1.5 * finite.max()       # off the finite scale, not at 100
        ticks = {t.get_text() for t in ax.get_xticklabels()}
        assert "∞" in ticks and "100" not in ticks
        assert "proximal / terminal slip tension ratio" in ax.get_title()
        assert "proximal / terminal slip tension ratio" in ax.get_xlabel()


def test_fig6_defines_its_abbreviations():
    key = sensitivity_figures.FIG6_KEY
    for word in ("EE: extrinsic extensor", "DI / PI: dorsal / palmar interosseous",
                 "(r/u): radial"):
        assert word in key

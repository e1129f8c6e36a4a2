"""The transverse band's pre-strain under the tone, swept (issue 23).

In the form-found variants the least-norm rule gives the band no tension under
the 10 N tone, so its rest length is its length in the settled network, and
the topology effect then depends on a few micrometres of slack.  Here the
pre-tension is a stated parameter: for each variant of `VARIANTS` (the
paper's band C2 → L, and the C1 → I band form-found under the tone) and each
pre-strain s of `PRESTRAINS`, the band's rest length is its length in the
variant's settled network under the tone divided by (1 + s) — everything else
(the other strings' rest lengths, the start positions, the loads) as in the
variant.  The with-transverse cases are solved again (in the same batched
solve as the variant's own cases of that structure) and the topology effect is
the sensitivity study's statistic (`changes`, ``floor_1N``: |Δ|/T0 with
T0 ≥ 1 N, and |Δ| in N) against the variant's own without-transverse cases,
per posture, over all loadings and per loading.  s = 0 is not exactly the
variant itself: there the band's rest length is its *drawn* length (set before
the settling), here its settled one.  A band of E·A = E·π r² = 785 N
pre-strained by s carries about E·A·s before loading (0.79 N at 0.1 %,
7.9 N at 1 %), less what the settling under that pull gives back.
"""
from __future__ import annotations

import numpy as np

from .. import finger
from ..artifacts import pyplot, save_figure
from .sensitivity_statistics import PAPER, changes

PRESTRAINS = (0.0, 0.0005, 0.001, 0.002, 0.005, 0.01)   # strain of the band under the tone
VARIANTS = ("transverse_c2_l", "rest_tone")             # the paper's band; C1 → I
BAND = ("transverse_r", "transverse_u")
KEY = "prestrain"


def prestrained(models: list, s: float) -> list:
    """Copies of loaded with-transverse ``models`` whose band's rest length is
    its length in the model's (settled) drawing / (1 + s)."""
    out = []
    for m in models:
        lengths = finger.path_lengths(m, m.positions)
        rest = m.named_rest_lengths().copy()
        for name in BAND:
            k = m.element_names.index(name)
            rest[k] = lengths[k] / (1.0 + s)
        out.append(m.with_rest_lengths(rest))
    return out


def add_cases(built: dict, variants) -> dict:
    """Add the sweep's case lists to `build_cases`' dict ``built`` under keys
    (variant, 'with_transverse', KEY, s), so `solve_cases` batches them with
    the variant's own structure.  Returns the keys added."""
    keys = []
    for v in VARIANTS:
        if v not in variants:
            continue
        cases, models = built[(v, "with_transverse")]
        for s in PRESTRAINS:
            key = (v, "with_transverse", KEY, s)
            built[key] = (cases, prestrained(models, s))
            keys.append(key)
    return keys


def summarise(built: dict, solved: dict, keys, per_variant: dict, postures) -> dict:
    """The summary.json block ``band_prestrain``."""
    from .sensitivity import ResultSlice
    out = {"definition": __doc__.split("\n\n")[1].replace("\n", " "),
           "units": {"prestrain": "strain (dimensionless; percent where named _percent)",
                     "relative_mean": "%", "relative_sd": "%", "absolute_mean": "N",
                     "absolute_sd": "N", "band_tension": "N"},
           "statistic": "floor_1N",
           "prestrain": list(PRESTRAINS),
           "prestrain_percent": [100.0 * s for s in PRESTRAINS],
           "paper": {p: dict(zip(("relative_mean", "relative_sd", "absolute_mean",
                                  "absolute_sd"), v)) for p, v in PAPER["topology"].items()},
           "variants": {}}
    for key in keys:
        v, topology, _, s = key
        cases, models = built[key]
        result, b0 = solved[id(built[key])]
        view = ResultSlice(result, b0, len(models))
        names = view.model.element_names
        strings = [k for k, e in enumerate(view.model.elements) if e.kind == finger_string()]
        table = {k: t for k, t in per_variant[v]["table"].items()
                 if k[0] == "without_transverse"}
        band = {p: {ld: [] for ld in finger.LOADINGS} for p in postures}
        tone_band = []
        for b, c in enumerate(cases):
            table[(c["topology"], c["insertion"], c["posture"], c["loading"])] = {
                names[k]: float(view.tension[b, k]) for k in strings}
            band[c["posture"]][c["loading"]] += [float(view.tension[b, names.index(n)])
                                                 for n in BAND]
        for m in models[:: len(finger.LOADINGS)]:
            ea = [m.elements[m.element_names.index(n)] for n in BAND]
            lengths = finger.path_lengths(m, m.positions)
            tone_band += [e.modulus * e.area * (lengths[m.element_names.index(n)]
                                                / e.rest_length - 1.0)
                          for e, n in zip(ea, BAND)]
        by_loading = {p: {} for p in postures}
        for ld in finger.LOADINGS:
            st = changes(table, "topology", postures, "floor_1N", loadings=(ld,))
            for p in postures:
                by_loading[p][ld] = st[p]
        entry = {"prestrain": s, "prestrain_percent": 100.0 * s,
                 "all_converged": bool(np.all(view.converged)),
                 "topology": changes(table, "topology", postures, "floor_1N"),
                 "by_loading": by_loading,
                 "band_tension": {p: {ld: float(np.mean(x)) for ld, x in d.items()}
                                  for p, d in band.items()},
                 "band_tension_at_drawing": float(np.mean(tone_band))}
        out["variants"].setdefault(v, []).append(entry)
    return out


def finger_string():
    from ..model import STRING
    return STRING


def figure(block: dict, postures, path) -> None:
    """Topology effect (relative and absolute mean ± SD) against the band's
    pre-strain, per posture, the paper's mean ± SD as a shaded band."""
    plt = pyplot()
    fig, axes = plt.subplots(2, len(postures), figsize=(5.2 * len(postures), 7.4),
                             squeeze=False, sharex=True)
    xs = np.arange(len(block["prestrain"]))
    colors = {"transverse_c2_l": "#c44e52", "rest_tone": "#4c72b0"}
    labels = {"transverse_c2_l": "band C2 → L (transverse_c2_l)",
              "rest_tone": "band C1 → I (rest_tone)"}
    for j, p in enumerate(postures):
        pp = block["paper"].get(p)
        for i, (stat, unit) in enumerate((("relative", "%"), ("absolute", "N"))):
            ax = axes[i, j]
            if pp:
                m, sd = pp[f"{stat}_mean"], pp[f"{stat}_sd"]
                ax.axhspan(max(0.0, m - sd), m + sd, color="0.85", zorder=0,
                           label="the paper's mean ± SD (§III)")
                ax.axhline(m, color="0.55", lw=1, zorder=0)
            for k, (v, entries) in enumerate(block["variants"].items()):
                mean = [e["topology"][p][f"{stat}_mean"] for e in entries]
                sd = [e["topology"][p][f"{stat}_sd"] for e in entries]
                off = (k - 0.5 * (len(block["variants"]) - 1)) * 0.12
                ax.errorbar(xs + off, mean, yerr=sd, color=colors.get(v), marker="o",
                            capsize=3, lw=1.8, elinewidth=0.8, alpha=0.9,
                            label=f"{labels.get(v, v)}: mean ± SD")
            ax.set_ylim(bottom=0)
            what = "relative |Δ|/T0 (T0 ≥ 1 N)" if i == 0 else "absolute |Δ|"
            paper = f"; paper {pp[f'{stat}_mean']:g} ± {pp[f'{stat}_sd']:g} {unit}" if pp else ""
            ax.set_title(f"{p}: {what}{paper}", fontsize=10)
            ax.set_ylabel(f"change when the band is added ({unit})")
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("band pre-strain under the 10 N tone (%)")
            ax.set_xticks(xs)
            ax.set_xticklabels([f"{x:g}" for x in block["prestrain_percent"]])
    handles, labs = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labs, loc="lower center", ncol=3, fontsize=9, frameon=False)
    fig.suptitle("Topology effect against the transverse band's pre-strain under the tone "
                 "(mean ± SD over all loadings)\nband E·A = 785 N: a pre-strain of 1 % ≈ 7.9 N before loading", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.98))
    save_figure(fig, path, dpi=110)
    plt.close(fig)

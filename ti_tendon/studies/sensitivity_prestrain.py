"""The transverse band's pre-strain under the tone, swept (issue 23).

In the form-found variants the least-norm rule gives the band no tension under
the 10 N tone, so its rest length is its length in the settled network, and
the topology effect then depends on a few micrometres of slack.  Here the
pre-tension is a stated parameter: for each variant of `VARIANTS` (the
paper's band C2 → L, and the C1 → I band form-found under the tone) and each
pre-strain s of `PRESTRAINS`, the band's rest length is its taut length in the
variant's settled network under the tone (its shortest path over the bones
between its settled ends, `taut_lengths`) divided by (1 + s) — everything else
(the other strings' rest lengths, the start positions, the loads) as in the
variant.  The with-transverse cases are solved again (in the same batched
solve as the variant's own cases of that structure) and the topology effect is
the sensitivity study's statistic (`changes`, ``floor_1N``: |Δ|/T0 with
T0 ≥ 1 N, and |Δ| in N) against the variant's own without-transverse cases,
per posture, over all loadings and per loading.  s = 0 is not the variant
itself: there the band's rest length is its *drawn* length, set before the
settling (extended, proximal insertion: 10.5 mm, against a taut length of
8.8 mm at the settled drawing, so the band is 16 % slack); here it is just
taut at the settled drawing.  A band of E·A = E·π r² = 785 N pre-strained by
s carries about E·A·s before loading (0.79 N at 0.1 %, 7.9 N at 1 %), less
what the network gives back as it moves under that pull.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .. import finger
from ..artifacts import pyplot, save_figure
from ..model import STRING
from ..solvers.relaxation import default_string_model
from .sensitivity_statistics import PAPER, changes

PRESTRAINS = (0.0, 0.0005, 0.001, 0.002, 0.005, 0.01)   # strain of the band under the tone
VARIANTS = ("transverse_c2_l", "rest_tone")             # the paper's band; C1 → I
BAND = ("transverse_r", "transverse_u")
KEY = "prestrain"
TAUT_MAX_ITER = 20_000   # sweeps for the band pulled taut between fixed ends
# With exact strings the band's length is its shortest path already: its ends
# are fixed, so the sweeps only iterate the path (8 inner iterations each; a cold
# path converges in a few).  The solve never meets its tolerance there — with no
# loads it is the absolute 1e-9 N, below T·|∇L| at the path's own tolerance
# (~700 N × 1e-9) — and ran all 20,000 sweeps (13 s of the study's 48).
TAUT_MAX_ITER_EXACT = 50


def taut_lengths(models: list) -> np.ndarray:
    """(len(models), 2) taut length (mm) of the band in each model's drawing:
    its ends held where they are (every user node fixed) and the band pulled
    taut (rest length 0.95 × the straight distance between its ends, which no
    path around the bones can be shorter than), so that its particles find the
    shortest path over the bones.  A slack band's own particles need not lie on
    that path (in the settled extended network of transverse_c2_l the path
    through them is 0.5 mm longer), so its path length through its particles is
    no measure of the length at which it becomes taut.  One batched solve
    (`finger.solve_networks`); with exact strings the length is the path's."""
    held, rests = [], []
    for m in models:
        fixed = m.fixed.copy()
        fixed[: m.n_user_nodes] = True
        h = dataclasses.replace(m, fixed=fixed, loads=np.zeros_like(m.loads))
        rest = h.named_rest_lengths().copy()
        for name in BAND:
            k = h.element_names.index(name)
            p = h.paths[k]
            rest[k] = 0.95 * float(np.linalg.norm(h.positions[p[-1]] - h.positions[p[0]]))
        held.append(h)
        rests.append(rest)
    sweeps = TAUT_MAX_ITER_EXACT if default_string_model() == "exact" else TAUT_MAX_ITER
    r = finger.solve_networks(held, rest_length=np.stack(rests), max_iter=sweeps)
    out = np.zeros((len(models), len(BAND)))
    for b, h in enumerate(held):
        # (the result's own length: with exact strings the path's — the
        # polyline through its samples is shorter over the arcs, ~0.1 %, which
        # made a pre-strain of 0.002 carry 2.50 N for E·A·s = 1.57 N; with the
        # chain the polyline through its particles)
        lengths = r.length[b]
        out[b] = [lengths[h.element_names.index(n)] for n in BAND]
    return out


def prestrained(models: list, s: float, taut: np.ndarray | None = None) -> list:
    """Copies of with-transverse ``models`` whose band's rest length is its taut
    length in the model's (settled) drawing (`taut_lengths`, or ``taut``
    (len(models), 2) mm) / (1 + s)."""
    taut = taut_lengths(models) if taut is None else taut
    out = []
    for m, lt in zip(models, taut):
        rest = m.named_rest_lengths().copy()
        for name, length in zip(BAND, lt):
            rest[m.element_names.index(name)] = length / (1.0 + s)
        out.append(m.with_rest_lengths(rest))
    return out


def add_cases(built: dict, variants) -> dict:
    """Add the sweep's case lists to `build_cases`' dict ``built`` under keys
    (variant, 'with_transverse', KEY, s), so `solve_cases` batches them with
    the variant's own structure.  Returns the keys added."""
    keys = []
    n = len(finger.LOADINGS)      # loadings vary fastest: models[::n] are the networks
    for v in VARIANTS:
        if v not in variants:
            continue
        cases, models = built[(v, "with_transverse")]
        taut = np.repeat(taut_lengths(models[::n]), n, axis=0)
        for s in PRESTRAINS:
            key = (v, "with_transverse", KEY, s)
            built[key] = (cases, prestrained(models, s, taut))
            keys.append(key)
    return keys


def summarise(built: dict, solved: dict, keys, per_variant: dict, postures) -> dict:
    """The summary.json block ``band_prestrain``."""
    out = {"definition": __doc__.split("\n\n")[1].replace("\n", " "),
           "units": {"prestrain": "strain (dimensionless; percent where named _percent)",
                     "relative_mean": "percent", "relative_sd": "percent", "absolute_mean": "N",
                     "absolute_sd": "N", "band_tension": "N",
                     "band_tension_nominal": "N (E·A·s, the band's pull at the settled "
                                             "drawing before anything moves)"},
           "statistic": "floor_1N",
           "prestrain": list(PRESTRAINS),
           "prestrain_percent": [100.0 * s for s in PRESTRAINS],
           "paper": {p: dict(zip(("relative_mean", "relative_sd", "absolute_mean",
                                  "absolute_sd"), v)) for p, v in PAPER["topology"].items()},
           "variants": {}}
    for key in keys:
        v, topology, _, s = key
        cases, models = built[key]
        result = solved[key]
        tension, converged = result.tension, result.converged
        names = result.model.element_names
        strings = [k for k, e in enumerate(result.model.elements) if e.kind == STRING]
        table = {k: t for k, t in per_variant[v]["table"].items()
                 if k[0] == "without_transverse"}
        band = {p: {ld: [] for ld in finger.LOADINGS} for p in postures}
        for b, c in enumerate(cases):
            table[(c["topology"], c["insertion"], c["posture"], c["loading"])] = {
                names[k]: float(tension[b, k]) for k in strings}
            band[c["posture"]][c["loading"]] += [float(tension[b, names.index(n)])
                                                 for n in BAND]
        e0 = models[0].elements[models[0].element_names.index(BAND[0])]
        by_loading = {p: {} for p in postures}
        for ld in finger.LOADINGS:
            st = changes(table, "topology", postures, "floor_1N", loadings=(ld,))
            for p in postures:
                by_loading[p][ld] = st[p]
        entry = {"prestrain": s, "prestrain_percent": 100.0 * s,
                 "all_converged": bool(np.all(converged)),
                 "topology": changes(table, "topology", postures, "floor_1N"),
                 "by_loading": by_loading,
                 "band_tension": {p: {ld: float(np.mean(x)) for ld, x in d.items()}
                                  for p, d in band.items()},
                 "band_tension_nominal": e0.modulus * e0.area * s}
        out["variants"].setdefault(v, []).append(entry)
    return out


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
                 "(mean ± SD over all loadings)\nband E·A = 785 N: a pre-strain of 1 % "
                 "≈ 7.9 N before loading", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.98))
    save_figure(fig, path, dpi=110)
    plt.close(fig)

"""Sensitivity of the 3-D extensor mechanism to topology, a parameter and
posture (paper §II-C and §III, Figs. 6 and 7), in every variant of the
modelling choices (issue 11).

Methods.  Winslow's rhombus (`ti_tendon.finger`) is draped over a generic
index finger whose joint nodes are fixed in a posture — *extended* (10° at the
MCP, PIP and DIP) and *flexed* (45°, 45°, 10°), neutral ad-abduction.  Two
topologies (without and with the transverse bands of Garcia-Elias) × two
insertions of the cross strings (proximal, distal) × the postures × three
symmetric loadings (extensor: EE 100 N, DI 10 N, PI 10 N; interosseous: 10,
100, 100; full: 100 each) give 24 equilibria per *variant* (`finger.VARIANTS`:
where the transverse band runs, how rest lengths are set, where the nodes
sit).  Every string has E = 1 GPa and radius 0.5 mm.  All networks of one
structure (a topology and, with the band, the band's ends) — every variant,
insertion, posture and loading — are solved in one batch.

We report every element's tension, the proximal (central) and terminal slip
tensions and their ratio, and the paper's statistics: the mean ± SD, per
posture, of the change in each network element's tension (the three input
tendons excluded: their tension is the applied load) when the transverse band
is added (pairs matched on insertion and loading), and when the cross strings
insert distally instead of proximally (matched on topology and loading).
Absolute changes (N) are over all such elements; relative ones (%) by each of
`DEFINITIONS`: ``floor_1N`` |Δ|/T0 where the baseline T0 ≥ 1 N (the paper's
residual; the first version's only statistic, kept as ``changes``),
``max_pair`` |Δ|/max(T0, T1) where that is ≥ 1 N, ``floor_5N`` |Δ|/T0 where
T0 ≥ 5 N — over all three loadings and per loading.  SD is the sample SD;
medians are reported too.

Validity checks (not targets): the terminal : central slip tension ratio
beside Lee et al.'s cadaver value ≈ 1.7 : 1 (Lee, Chen, Towles & Kamper,
J. Biomech. Eng. 130:051014, 2008), and whether the lateral bands move
palmarly at the PIP in flexion (Harris & Rutledge, J. Bone Joint Surg. Am.
54:713–726, 1972): `finger.lateral_band_angle_at_pip` in the flexed against
the extended posture, matched on network and loading.

Run it with ``ti-tendon study sensitivity [--out DIR] [--postures ...]
[--no-rerun]`` or `run`.
"""
from __future__ import annotations

import csv
import io
import sys
import time
from pathlib import Path

import numpy as np

from .. import finger
from ..io import model_to_toml, write_atomic, write_json
from ..model import STRING
from ..solver import solve

PAPER = {  # §III: mean ± SD of the change, relative % and absolute N
    "topology": {"extended": (12, 14, 7, 11), "flexed": (31, 44, 8, 6)},
    "insertion": {"extended": (50, 91, 11, 14), "flexed": (52, 43, 19, 10)},
}
INPUTS = ("EE", "DI", "PI")
RELATIVE_FLOOR = 1.0   # N: smallest baseline tension for a relative change (floor_1N)
STAT_KEYS = ("relative_mean", "relative_sd", "absolute_mean", "absolute_sd")
DEFINITIONS = {
    "floor_1N": "|Δ| / T0 over elements whose baseline tension T0 ≥ 1 N (the paper's "
                "1 N residual as the floor)",
    "max_pair": "|Δ| / max(T0, T1) over elements with max(T0, T1) ≥ 1 N (bounded by 100 %)",
    "floor_5N": "|Δ| / T0 over elements whose baseline tension T0 ≥ 5 N",
}
LEE_2008_TERMINAL_TO_CENTRAL = 1.7   # Lee et al. 2008, cadaver, ≈ constant across postures
NETWORKS = (("without_transverse", "proximal"), ("without_transverse", "distal"),
            ("with_transverse", "proximal"), ("with_transverse", "distal"))


def case_name(c: dict) -> str:
    return f"{c['topology']}-{c['insertion']}-{c['posture']}-{c['loading']}"


def _postures(postures) -> dict:
    """{name: (MCP, PIP, DIP)} from names or (name, angles) pairs or a mapping."""
    if isinstance(postures, dict):
        return {str(k): finger.posture_angles(v) for k, v in postures.items()}
    out = {}
    for p in postures:
        if isinstance(p, str):
            out[p] = finger.posture_angles(p)
        else:
            name, angles = p
            out[str(name)] = finger.posture_angles(angles)
    return out


def _say(progress, msg: str) -> None:
    if progress:
        print(f"sensitivity: {msg}", file=sys.stderr, flush=True)


def structure_key(variant: str, topology: str) -> tuple:
    """Networks with equal keys share one structure (solved in one batch)."""
    v = finger.get_variant(variant)
    return (topology, v.band if topology == "with_transverse" else None)


def build_cases(variants, postures: dict, geometries=(None,)) -> dict:
    """Loaded models of every case: {(variant, topology): (cases, models)} with
    cases in geometry × insertion × posture × loading order.  ``geometries`` is
    a list used for every variant (None: the variant's own layout) or a mapping
    {layout name: list}.  Variants whose cases would be identical (e.g. the
    without-transverse networks of two variants that differ only in the band)
    share one list object."""
    out, made = {}, {}
    for vname in variants:
        v = finger.get_variant(vname)
        geoms = geometries[v.layout] if isinstance(geometries, dict) else geometries
        for topology in finger.TOPOLOGIES:
            same = (topology, v.rest, v.layout,
                    v.band if topology == "with_transverse" else None)
            if same in made:
                out[(vname, topology)] = made[same]
                continue
            unloaded = finger.networks(vname, topology, list(postures.items()),
                                       finger.INSERTIONS, geoms)
            cases, models = [], []
            for m in unloaded:
                c0 = m.extras["case"]
                for loading in finger.LOADINGS:
                    cases.append(dict(topology=topology, insertion=c0["insertion"],
                                      posture=c0["posture"], loading=loading))
                    models.append(finger.with_loading(m, loading))
            made[same] = out[(vname, topology)] = (cases, models)
    return out


class _Joined:
    """Per-network arrays of several Results (one per set of bone radii) in
    the order of their networks: the parts of `Result` the studies read."""

    FIELDS = ("tension", "tension_internal", "positions", "reaction", "loads", "residual",
              "converged", "iterations", "tolerance", "node_residual", "strain")

    def __init__(self, parts):
        self.parts = parts            # [(Result, [network index, ...]), ...]
        self.model = parts[0][0].model
        self._where = {}
        for p, (r, idx) in enumerate(parts):
            for j, i in enumerate(idx):
                self._where[i] = (r, j)
        self._cache = {}

    def locate(self, i: int):
        """(Result, batch index) of network ``i``."""
        return self._where[i]

    def __getattr__(self, name):
        if name not in _Joined.FIELDS:
            raise AttributeError(name)
        if name not in self._cache:
            self._cache[name] = np.stack([getattr(r, name)[j] for r, j in
                                          (self._where[i] for i in range(len(self._where)))])
        return self._cache[name]


def solve_cases(built: dict, progress=None, max_iter: int = 200_000) -> dict:
    """Solve every distinct case list of `build_cases`, one `solve` call per
    structure and set of bone radii (`finger.same_bones`: a batch takes its
    capsules from its first model): {id(case list): (joined results, first index)}."""
    groups = {}
    for (vname, topology), cm in built.items():
        g = groups.setdefault(structure_key(vname, topology), {})
        g[id(cm)] = cm
    out = {}
    done = 0
    total = sum(len(cm[1]) for g in groups.values() for cm in g.values())
    for key, g in groups.items():
        t0 = time.perf_counter()
        models = [m for cm in g.values() for m in cm[1]]
        parts = []
        for idx in finger.same_bones(models):
            sub = [models[i] for i in idx]
            parts.append((solve(sub[0], positions=np.stack([m.positions for m in sub]),
                                rest_length=np.stack([m.named_rest_lengths() for m in sub]),
                                loads=np.stack([m.loads for m in sub]), max_iter=max_iter),
                          idx))
        result = _Joined(parts)
        start = 0
        for k, cm in g.items():
            out[k] = (result, start)
            start += len(cm[1])
        done += len(models)
        _say(progress, f"{done}/{total} networks solved ({key[0]}"
                       f"{', band ' + key[1] if key[1] else ''}: {len(models)} in "
                       f"{len(parts)} call(s), {time.perf_counter() - t0:.1f} s, "
                       f"{int(np.sum(~result.converged))} not converged)")
    return out


class _View:
    """Slice b0:b0+n of a batched Result (tension, positions, residual ...)."""

    def __init__(self, result, b0: int, n: int):
        self.r, self.b0, self.n = result, b0, n
        self.model = result.model

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.r, name)[self.b0: self.b0 + self.n]

    def result_at(self, b: int):
        """(`Result`, batch index) of network ``b`` of this slice."""
        return self.r.locate(self.b0 + b)


def changes(table: dict, factor: str, postures, definition: str = "floor_1N",
            loadings=None) -> dict:
    """The paper's statistics for one factor ('topology' or 'insertion').

    ``table`` maps (topology, insertion, posture, loading) to {element: tension};
    ``definition`` is a key of `DEFINITIONS`; ``loadings`` restricts the pairs."""
    if definition not in DEFINITIONS:
        raise ValueError(f"definition must be one of {', '.join(DEFINITIONS)}")
    before, after = (("without_transverse", "with_transverse") if factor == "topology"
                     else ("proximal", "distal"))
    floor = {"floor_1N": RELATIVE_FLOOR, "max_pair": RELATIVE_FLOOR, "floor_5N": 5.0}[definition]
    out = {}
    for posture in postures:
        rel, ab = [], []
        for key, t0 in table.items():
            topo, ins, pos, load = key
            if pos != posture or (topo if factor == "topology" else ins) != before:
                continue
            if loadings is not None and load not in loadings:
                continue
            other = (after, ins, pos, load) if factor == "topology" else (topo, after, pos, load)
            if other not in table:
                continue
            t1 = table[other]
            for element, a in t0.items():
                if element in INPUTS or element not in t1:
                    continue
                d = abs(t1[element] - a)
                ab.append(d)
                if definition == "max_pair":
                    big = max(a, t1[element])
                    if big >= floor:
                        rel.append(100.0 * d / big)
                elif a >= floor:
                    rel.append(100.0 * d / a)
        sd = lambda x: float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")
        out[posture] = {"relative_mean": float(np.mean(rel)) if rel else float("nan"),
                        "relative_sd": sd(rel),
                        "absolute_mean": float(np.mean(ab)) if ab else float("nan"),
                        "absolute_sd": sd(ab),
                        "relative_median": float(np.median(rel)) if rel else float("nan"),
                        "absolute_median": float(np.median(ab)) if ab else float("nan"),
                        "n_absolute": len(ab), "n_relative": len(rel)}
    return out


def statistics(table: dict, postures) -> dict:
    """Every definition, over all loadings and per loading:
    {definition: {"all": {factor: {posture: stats}}, "by_loading": {factor:
    {posture: {loading: stats}}}}}."""
    out = {}
    for d in DEFINITIONS:
        allf = {f: changes(table, f, postures, d) for f in ("topology", "insertion")}
        by = {f: {p: {} for p in postures} for f in ("topology", "insertion")}
        for f in by:
            for loading in finger.LOADINGS:
                s = changes(table, f, postures, d, loadings=(loading,))
                for p in postures:
                    by[f][p][loading] = s[p]
        out[d] = {"all": allf, "by_loading": by}
    return out


def per_network(values: dict, postures) -> dict:
    """{posture: {loading: [value per network in `NETWORKS` order]}} from
    {(topology, insertion, posture, loading): value}."""
    return {p: {ld: [values.get((t, i, p, ld)) for t, i in NETWORKS]
                for ld in finger.LOADINGS} for p in postures}


def variant_summary(vname: str, cases, models, view, postures) -> dict:
    """Cases, table, statistics, slip ratios and validity checks of one variant."""
    names = view.model.element_names
    strings = [k for k, e in enumerate(view.model.elements) if e.kind == STRING]
    table, summary_cases, ratio, tc, angle = {}, [], {}, {}, {}
    for b, (c, m) in enumerate(zip(cases, models)):
        key = (c["topology"], c["insertion"], c["posture"], c["loading"])
        table[key] = {names[k]: float(view.tension[b, k]) for k in strings}
        ps, ts = table[key]["proximal_slip"], table[key]["terminal_slip"]
        ratio[key] = ps / ts if ts > 0 else None
        tc[key] = ts / ps if ps > 0 else None
        angle[key] = finger.lateral_band_angle_at_pip(m, view.positions[b])
        summary_cases.append(dict(c, variant=vname, converged=bool(view.converged[b]),
                                  residual=float(view.residual[b]),
                                  iterations=int(view.iterations[b]),
                                  proximal_slip=ps, terminal_slip=ts, ratio=ratio[key],
                                  lateral_band_angle_pip=angle[key]))
    return {"cases": summary_cases, "table": table, "ratio": ratio, "tc": tc, "angle": angle}


def _checks(vs: dict, postures) -> dict:
    """Lee et al.'s ratio and Harris & Rutledge's palmar shift, for one variant."""
    tc = [v for v in vs["tc"].values() if v is not None]
    out = {"terminal_to_central": per_network(vs["tc"], postures),
           "terminal_to_central_mean": float(np.mean(tc)) if tc else None,
           "terminal_to_central_range": [float(min(tc)), float(max(tc))] if tc else None,
           "lee_2008": LEE_2008_TERMINAL_TO_CENTRAL,
           "lateral_band_angle_pip_deg": per_network(vs["angle"], postures)}
    if "extended" in postures and "flexed" in postures:
        shifts = [vs["angle"][(t, i, "flexed", ld)] - vs["angle"][(t, i, "extended", ld)]
                  for t, i in NETWORKS for ld in finger.LOADINGS
                  if (t, i, "flexed", ld) in vs["angle"]]
        out["palmar_shift_deg"] = {"mean": float(np.mean(shifts)),
                                   "min": float(np.min(shifts)), "max": float(np.max(shifts))}
        out["lateral_bands_move_palmarly"] = bool(np.all(np.asarray(shifts) > 0))
    return out


def _public(vs: dict, vname: str, postures) -> dict:
    st = statistics(vs["table"], postures)
    return {"description": finger.VARIANTS[vname].description,
            "choices": {"band": finger.VARIANTS[vname].band,
                        "rest": finger.VARIANTS[vname].rest,
                        "layout": finger.VARIANTS[vname].layout},
            "all_converged": all(c["converged"] for c in vs["cases"]),
            "changes": st["floor_1N"]["all"],
            "statistics": st,
            "slip_ratio": per_network(vs["ratio"], postures),
            "checks": _checks(vs, postures),
            "cases": vs["cases"]}


# --- figures -----------------------------------------------------------------
NETWORK_STYLE = {("without_transverse", "proximal"): ("#4c72b0", "without transverse, proximal"),
                 ("without_transverse", "distal"): ("#9ab6e0", "without transverse, distal"),
                 ("with_transverse", "proximal"): ("#c44e52", "with transverse, proximal"),
                 ("with_transverse", "distal"): ("#eba0a2", "with transverse, distal")}


def _png(fig, path) -> None:
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


SLACK_TENSION = 1e-6   # N: at or below this a present string counts as slack


def fig6(table: dict, postures, path, title: str = "") -> None:
    """Tension per element across the four networks, per posture and loading;
    one y-scale for every panel; slack (present, no tension) and absent
    (the transverse band without it) drawn differently."""
    plt = _plt()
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
    fig.tight_layout(rect=(0, 0, 1, 0.93))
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
        ax.set_ylabel("proximal slip / terminal slip tension (log scale)")

def fig7(summary_cases: list, postures, path, title: str = "") -> None:
    """Proximal/terminal slip tension ratio per loading and posture, four networks."""
    plt = _plt()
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
    """The change-in-tension statistics (floor_1N relative and absolute, mean ±
    SD) of every variant beside the paper's values."""
    plt = _plt()
    names = list(variants)
    colors = plt.get_cmap("tab10")(np.arange(len(names)))
    groups = [(f, p) for f in ("topology", "insertion") for p in postures]
    fig, axes = plt.subplots(1, 2, figsize=(14, 4.8))
    what = {"topology": "adding the band", "insertion": "distal insertion"}
    for ax, (mean_key, sd_key, unit) in zip(axes, (("relative_mean", "relative_sd", "%"),
                                                   ("absolute_mean", "absolute_sd", "N"))):
        w = 0.8 / (len(names) + 1)
        for gi, (f, p) in enumerate(groups):
            for k, v in enumerate(names):
                s = variants[v]["changes"][f][p]
                ax.bar(gi + (k - len(names) / 2) * w, s[mean_key], w, yerr=s[sd_key],
                       color=colors[k], capsize=2, ecolor="#555",
                       label=v if gi == 0 else None)
            pp = PAPER[f].get(p)
            if pp:
                m, sd = (pp[0], pp[1]) if unit == "%" else (pp[2], pp[3])
                ax.bar(gi + (len(names) / 2) * w, m, w, yerr=sd, color="white", ec="k",
                       hatch="//", capsize=2, label="paper" if gi == 0 else None)
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([f"{what[f]}\n{p}" for f, p in groups], fontsize=9)
        ax.set_ylabel(f"change in element tension ({unit}), mean ± SD")
        ax.set_ylim(bottom=0)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("relative (|Δ| / T0, T0 ≥ 1 N)", fontsize=10)
    axes[1].set_title("absolute (|Δ|, N)", fontsize=10)
    axes[1].legend(fontsize=8, loc="upper left")
    fig.suptitle("Change in element tension: every variant beside the paper (§III)",
                 fontsize=11)
    fig.tight_layout()
    _png(fig, path)


def fig_variant_ratios(variants: dict, postures, path) -> None:
    """Slip ratio ranges (four networks) per variant, posture and loading."""
    plt = _plt()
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
        ax.axhline(1 / LEE_2008_TERMINAL_TO_CENTRAL, color="#2a2", lw=1, ls=":",
                   label="Lee et al. 2008 (terminal : central ≈ 1.7)" if i == 0 else None)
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
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle("Slip tension ratio in every variant (bar: range over the four networks; "
                 "▲ n×∞: n networks with a slack terminal slip)",
                 fontsize=11)
    fig.tight_layout()
    _png(fig, path)


# --- the Rerun recording ---------------------------------------------------------
def _recording(path):
    import rerun.blueprint as rrb
    from ..recording import new_recording, tension_views

    rec = new_recording("ti-tendon sensitivity", path, blueprint=False)
    rec.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/", contents="/network/**", name="finger"),
            rrb.Vertical(rrb.TextDocumentView(origin="/case", name="case"),
                         rrb.TimeSeriesView(origin="/slips", name="slip tensions (N)"),
                         *tension_views(),     # every element's tension, the colour legend
                         row_shares=[1, 2, 2, 1]),
            column_shares=[3, 1]),
        rrb.TimePanel(timeline="case"),
        collapse_panels=True))
    return rec


def _log_cases(rec, start: int, cases, view, tension_max: float) -> None:
    import rerun as rr
    from ..recording import log_network

    names = view.model.element_names
    for b, c in enumerate(cases):
        k = start + b
        rec.set_time("case", sequence=k)
        log_network(rec, *view.result_at(b), tension_max=tension_max)
        ps = view.tension[b, names.index("proximal_slip")]
        ts = view.tension[b, names.index("terminal_slip")]
        rec.log("case", rr.TextDocument(
            f"**case {k}** ({c.get('variant', '')}): {c['topology'].replace('_', ' ')}, "
            f"{c['insertion']} insertion, {c['posture']}, {c['loading']} loading\n\n"
            f"proximal slip {ps:.1f} N, terminal slip {ts:.1f} N, residual "
            f"{view.residual[b]:.1e} N; colour scale 0–{tension_max:.0f} N",
            media_type=rr.MediaType.MARKDOWN))
        rec.log("slips/proximal", rr.Scalars(float(ps)))
        rec.log("slips/terminal", rr.Scalars(float(ts)))


# --- the study -------------------------------------------------------------------
def _csv(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["variant", "topology", "insertion", "posture", "loading", "element",
                "tension", "strain"])
    w.writerows(rows)
    return buf.getvalue()


def run(out="results/sensitivity", postures=("extended", "flexed"), rerun: bool = True,
        progress: bool = True, variants=None) -> dict:
    """Run the study and write its outputs into ``out`` (see the README).

    ``postures``: names from `finger.POSTURES`, or (name, (MCP, PIP, DIP))
    pairs, or a mapping; ``variants``: names from `finger.VARIANTS` (default
    all; the default variant is always included).  Returns the summary dict
    (also in summary.json); its top-level ``cases`` and ``changes`` and the
    figures fig6/fig7 are the default variant's."""
    out = Path(out)
    (out / "models").mkdir(parents=True, exist_ok=True)
    postures = _postures(postures)
    variants = list(finger.VARIANTS) if variants is None else list(variants)
    for v in variants:
        finger.get_variant(v)
    if finger.DEFAULT_VARIANT not in variants:
        variants.insert(0, finger.DEFAULT_VARIANT)
    t0 = time.perf_counter()
    built = build_cases(variants, postures)
    build_s = time.perf_counter() - t0
    _say(progress, f"{len(variants)} variants built in {build_s:.1f} s")
    t1 = time.perf_counter()
    solved = solve_cases(built, progress)
    solve_s = time.perf_counter() - t1
    rows, per_variant, views = [], {}, {}
    for vname in variants:
        cases, models, vparts = [], [], []
        for topology in finger.TOPOLOGIES:
            cm = built[(vname, topology)]
            result, b0 = solved[id(cm)]
            view = _View(result, b0, len(cm[1]))
            vparts.append((cm[0], view))
            vs = variant_summary(vname, cm[0], cm[1], view, postures)
            cases.append(vs)
            models.append(cm)
            names = view.model.element_names
            strings = [k for k, e in enumerate(view.model.elements) if e.kind == STRING]
            for b, c in enumerate(cm[0]):
                for k in strings:
                    rows.append([vname, c["topology"], c["insertion"], c["posture"],
                                 c["loading"], names[k], f"{view.tension[b, k]:.6f}",
                                 f"{view.strain[b, k]:.6e}"])
            folder = out / "models" if vname == finger.DEFAULT_VARIANT else \
                out / "models" / vname
            folder.mkdir(parents=True, exist_ok=True)
            for c, m in zip(*cm):
                write_atomic(folder / f"{case_name(c)}.toml", model_to_toml(
                    m, header=f"ti-tendon sensitivity study, variant {vname}: "
                              f"{case_name(c)}\nsolve with: ti-tendon solve "
                              f"{case_name(c)}.toml --json out.json"))
        merged = {k: {**cases[0][k], **cases[1][k]} if isinstance(cases[0][k], dict)
                  else cases[0][k] + cases[1][k] for k in cases[0]}
        per_variant[vname] = merged
        views[vname] = vparts
    write_atomic(out / "tensions.csv", _csv(rows))
    pv = {v: _public(per_variant[v], v, list(postures)) for v in variants}
    d = pv[finger.DEFAULT_VARIANT]
    summary = {"default_variant": finger.DEFAULT_VARIANT,
               "cases": d["cases"], "changes": d["changes"],
               "variants": pv,
               "networks": [list(n) for n in NETWORKS],
               "definitions": DEFINITIONS,
               "paper": {f: {p: dict(zip(STAT_KEYS, v)) for p, v in dd.items()}
                         for f, dd in PAPER.items()},
               "postures": {k: list(v) for k, v in postures.items()},
               "build_seconds": build_s, "solve_seconds": solve_s, "complete": True}
    write_json(out / "summary.json", summary)
    plist = list(postures)
    tdef = per_variant[finger.DEFAULT_VARIANT]["table"]
    note = f" — variant {finger.DEFAULT_VARIANT}"
    fig6(tdef, plist, out / "fig6_tensions.png", note)
    fig7(d["cases"], plist, out / "fig7_slip_ratio.png", note)
    fig_changes(pv, plist, out / "fig_changes.png")
    fig_variant_ratios(pv, plist, out / "fig_variant_ratios.png")
    if rerun:
        tmax = max(max(t.values()) for v in per_variant.values() for t in v["table"].values())
        rec = _recording(out / "sensitivity.rrd")
        k = 0
        for vname in variants:
            for cases_, view in views[vname]:
                _log_cases(rec, k, [dict(c, variant=vname) for c in cases_], view, tmax)
                k += len(cases_)
        rec.flush()
        rec.disconnect()
    return summary


def _fmt_stats(s: dict) -> str:
    return (f"{s['relative_mean']:5.1f} ± {s['relative_sd']:5.1f} % "
            f"({s['absolute_mean']:4.1f} ± {s['absolute_sd']:4.1f} N)")


def report(summary: dict) -> str:
    """The default variant's cases, and every variant's statistics beside the paper's."""
    lines = [f"variant {summary.get('default_variant', '')} (default):",
             f"{'topology':20s} {'insertion':9s} {'posture':9s} {'loading':12s} "
             f"{'proximal':>9s} {'terminal':>9s} {'ratio':>6s} {'sweeps':>7s} {'residual':>9s}"]
    for c in summary["cases"]:
        ratio = f"{c['ratio']:6.2f}" if c["ratio"] is not None else "   inf"
        lines.append(f"{c['topology']:20s} {c['insertion']:9s} {c['posture']:9s} "
                     f"{c['loading']:12s} {c['proximal_slip']:9.2f} {c['terminal_slip']:9.2f} "
                     f"{ratio} {c['iterations']:7d} {c['residual']:9.1e}"
                     + ("" if c["converged"] else "  NOT CONVERGED"))
    what = {"topology": "adding the transverse band", "insertion": "distal insertion"}
    for vname, v in summary.get("variants", {}).items():
        lines += ["", f"{vname}: change in element tension, mean ± SD (|Δ|/T0, T0 ≥ 1 N)"
                  f"{'' if v['all_converged'] else '  — NOT ALL CONVERGED'}  |  paper"]
        for f, by_posture in v["changes"].items():
            for p, s in by_posture.items():
                pp = PAPER.get(f, {}).get(p)
                paper = f"{pp[0]} ± {pp[1]} % ({pp[2]} ± {pp[3]} N)" if pp else "—"
                lines.append(f"  {what[f]:27s} {p:9s} {_fmt_stats(s)}  |  {paper}")
        for p, by in v["slip_ratio"].items():
            rs = [r for r in by["extensor"] if r]
            if rs:
                lines.append(f"  slip ratio, {p}, extensor loading: {min(rs):.2f} – {max(rs):.2f}")
    return "\n".join(lines)


def main(args) -> int:
    """``ti-tendon study sensitivity``: exit 0, or 3 if a case did not converge."""
    t0 = time.perf_counter()
    summary = run(args.out, postures=args.postures, rerun=not args.no_rerun, progress=True)
    print(report(summary))
    n_all = sum(len(v["cases"]) for v in summary["variants"].values())
    bad = {v: sum(not c["converged"] for c in s["cases"])
           for v, s in summary["variants"].items()}
    print(f"\n{n_all} cases ({len(summary['variants'])} variants) in "
          f"{time.perf_counter() - t0:.1f} s ({summary['solve_seconds']:.1f} s solving); "
          f"outputs in {args.out}", file=sys.stderr)
    if bad[summary["default_variant"]]:
        print(f"ti-tendon: {bad[summary['default_variant']]} case(s) of the default variant "
              "did not converge", file=sys.stderr)
        return 3
    for v, n in bad.items():
        if n:
            print(f"ti-tendon: note: variant {v}: {n} case(s) did not converge "
                  "(reported as all_converged: false)", file=sys.stderr)
    return 0

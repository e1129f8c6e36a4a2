"""The sensitivity study's statistics (paper §III): the change in element
tension when the transverse band is added or the insertion moves distally,
by each definition of `DEFINITIONS`, slip ratios per network, and the
validity checks against Lee et al. (2008) and Harris & Rutledge (1972)."""
from __future__ import annotations

import math

import numpy as np

from .. import finger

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
        quartile = lambda x, q: float(np.percentile(x, q)) if x else float("nan")
        out[posture] = {"relative_mean": float(np.mean(rel)) if rel else float("nan"),
                        "relative_sd": sd(rel),
                        "absolute_mean": float(np.mean(ab)) if ab else float("nan"),
                        "absolute_sd": sd(ab),
                        "relative_median": float(np.median(rel)) if rel else float("nan"),
                        "absolute_median": float(np.median(ab)) if ab else float("nan"),
                        # first and third quartiles (skewed data: 113 ± 239 % reads
                        # better with its median and quartiles beside it)
                        "relative_q1": quartile(rel, 25), "relative_q3": quartile(rel, 75),
                        "absolute_q1": quartile(ab, 25), "absolute_q3": quartile(ab, 75),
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


def validity_checks(vs: dict, postures) -> dict:
    """Lee et al.'s ratio and Harris & Rutledge's palmar shift, for one variant."""
    tc = [v for v in vs["tc"].values() if v is not None]
    out = {"terminal_to_central": per_network(vs["tc"], postures),
           "terminal_to_central_mean": float(np.mean(tc)) if tc else None,
           "terminal_to_central_range": [float(min(tc)), float(max(tc))] if tc else None,
           "lee_2008": LEE_2008_TERMINAL_TO_CENTRAL,
           "lateral_band_angle_pip": per_network(vs["angle"], postures)}
    if "extended" in postures and "flexed" in postures:
        shifts = [vs["angle"][(t, i, "flexed", ld)] - vs["angle"][(t, i, "extended", ld)]
                  for t, i in NETWORKS for ld in finger.LOADINGS
                  if (t, i, "flexed", ld) in vs["angle"]]
        out["palmar_shift_deg"] = {"mean": float(np.mean(shifts)),
                                   "min": float(np.min(shifts)), "max": float(np.max(shifts))}
        out["lateral_bands_move_palmarly"] = bool(np.all(np.asarray(shifts) > 0))
    return out


def public_summary(vs: dict, vname: str, postures) -> dict:
    """One variant's summary.json entry: its choices, statistics, slip ratios,
    checks and cases, from `variant_summary`'s record ``vs``."""
    st = statistics(vs["table"], postures)
    return {"description": finger.VARIANTS[vname].description,
            "choices": {"band": finger.VARIANTS[vname].band,
                        "rest": finger.VARIANTS[vname].rest,
                        "layout": finger.VARIANTS[vname].layout},
            "all_converged": all(c["converged"] for c in vs["cases"]),
            "changes": st["floor_1N"]["all"],
            "statistics": st,
            "slip_ratio": per_network(vs["ratio"], postures),
            "checks": validity_checks(vs, postures),
            "cases": vs["cases"]}


def ratio_extremes(ratios) -> tuple[float, float]:
    """(min, max) slip ratio over the networks, a slack terminal slip counting
    as +inf."""
    vals = [math.inf if r is None else r for r in ratios]
    return min(vals), max(vals)

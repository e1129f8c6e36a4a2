"""The estimation–exploration study's statistics and tables (`ti_tendon.studies.eea`):
each arm's error per test count (mean ± SE over runs), Welch's one-sided test
against random tests, the markdown tables, and the per-run diagnosis
(stalls, the chooser's score against the true error)."""
from __future__ import annotations

import numpy as np


def welch_less(a, b) -> float | None:
    """One-sided Welch t-test p-value for mean(a) < mean(b) (None if undefined)."""
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return None
    scale = max(np.abs(a).max(), np.abs(b).max(), 1e-300)
    if np.ptp(a) <= 1e-12 * scale and np.ptp(b) <= 1e-12 * scale:
        return None   # no spread in either arm: the t statistic is undefined
    with np.errstate(all="ignore"):
        p = stats.ttest_ind(a, b, equal_var=False, alternative="less").pvalue
    p = float(p)
    return p if np.isfinite(p) else None


def summarize(errors: dict, n_tests: int, baseline: str = "random") -> dict:
    """Means, standard errors and per-test-count p-values from {arm: [[per run]]}.

    ``p_values_by_arm[arm][k]``: Welch's one-sided test that ``arm``'s mean
    error after k + 1 tests is below ``baseline``'s; ``se_separated_by_arm``:
    the paper's criterion (the arm's mean + SE below the baseline's mean − SE).
    ``p_values`` / ``se_separated``: those of the first arm that is not the
    baseline (the documented keys)."""
    out = {"mean": {}, "se": {}, "p_values": [], "se_separated": [], "p_values_by_arm": {},
           "se_separated_by_arm": {}}
    for arm, runs in errors.items():
        mean, se = [], []
        for k in range(n_tests):
            v = np.array([r[k] for r in runs if len(r) > k], float)
            mean.append(float(v.mean()) if len(v) else None)
            se.append(float(v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None)
        out["mean"][arm], out["se"][arm] = mean, se
    others = [a for a in errors if a != baseline]
    if baseline in errors:
        for arm in others:
            pv, sep = [], []
            for k in range(n_tests):
                a = [r[k] for r in errors[arm] if len(r) > k]
                b = [r[k] for r in errors[baseline] if len(r) > k]
                pv.append(welch_less(a, b))
                mi, si = out["mean"][arm][k], out["se"][arm][k]
                mr, sr = out["mean"][baseline][k], out["se"][baseline][k]
                sep.append(None if None in (mi, si, mr, sr) else bool(mi + si < mr - sr))
            out["p_values_by_arm"][arm], out["se_separated_by_arm"][arm] = pv, sep
        if others:
            out["p_values"] = out["p_values_by_arm"][others[0]]
            out["se_separated"] = out["se_separated_by_arm"][others[0]]
    return out


def comparison_table(summary: dict, counts=(6, 10, 20)) -> str:
    """A markdown table, one row per arm: the max held-out error after each of
    ``counts`` tests (mean ± SE over runs; counts beyond the study are left
    out), Welch's one-sided p against random, the mean score–error Spearman ρ,
    and where the chosen tests lie (edge and repeat fractions, means over
    runs) and how often populations stall."""
    n = int(summary["n_tests"])
    ks = [k for k in counts if k <= n] or [n]
    head = (["chooser"] + [f"error after {k} (p)" for k in ks]
            + ["Spearman ρ (score, true error)", "edge fraction", "repeats", "stalls"])
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    fmt = lambda v, d=3: "—" if v is None else f"{v:.{d}f}"
    for arm, a in summary["arms"].items():
        cells = [arm]
        for k in ks:
            m, se = summary["mean"][arm][k - 1], summary["se"][arm][k - 1]
            p = (summary["p_values_by_arm"].get(arm) or [None] * n)[k - 1]
            cells.append(f"{fmt(m)} ± {fmt(se)}" + ("" if arm == "random" else f" ({fmt(p)})"))
        cells += [fmt(a["diagnosis"]["spearman_mean"], 2), fmt(a["edge_fraction_mean"], 2),
                  fmt(a["repeat_fraction_mean"], 2), fmt(a["stall_fraction_mean"], 2)]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def pooled_table(combined: dict, counts=(6, 10, 20)) -> str:
    """The markdown table of `run_generated`'s summary: per arm, the pooled
    error (each run's error ÷ its target's mean error after the first test)
    after each of ``counts`` tests with Welch's p against random, the mean
    Spearman ρ over targets, and per target the arm's mean error after the
    last test."""
    pooled, names = combined["pooled"], list(combined["targets"])
    n = len(next(iter(pooled["mean"].values())))
    ks = [k for k in counts if k <= n] or [n]
    if n not in ks:
        ks.append(n)
    head = (["chooser"] + [f"pooled error after {k} (p)" for k in ks]
            + ["Spearman ρ (mean over targets)"] + [f"{t} after {n}" for t in names])
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    fmt = lambda v, d=3: "—" if v is None else f"{v:.{d}f}"
    for arm in pooled["mean"]:
        cells = [arm]
        for k in ks:
            m, se = pooled["mean"][arm][k - 1], pooled["se"][arm][k - 1]
            pv = (pooled["p_values_by_arm"].get(arm) or [None] * n)[k - 1]
            cells.append(f"{fmt(m)} ± {fmt(se)}" + ("" if arm == "random" else f" ({fmt(pv)})"))
        rho = [combined["targets"][t]["arms"][arm]["diagnosis"]["spearman_mean"] for t in names]
        cells.append(fmt(_mean_of(rho), 2))
        cells += [fmt(combined["targets"][t]["mean"][arm][n - 1], 2) for t in names]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def stall_fraction(records, stagnation: int) -> float | None:
    """Share of population-cycles after the first whose best never improved on
    the model it restarted from (stopped after exactly ``stagnation``
    generations); None before a second cycle."""
    g = [n for r in records[1:] for n in r["generations"]]
    return float(np.mean([n == stagnation for n in g])) if g else None


def diagnosis_of(records) -> dict:
    """Per cycle of one run: the diagnosis's Spearman ρ and top-10 % overlap
    (None where the cycle has none: the first test, the random chooser)."""
    d = [r.get("diagnosis") or {} for r in records]
    return {"spearman": [x.get("spearman") for x in d],
            "top10_overlap": [x.get("top10_overlap") for x in d],
            "top10_size": [x.get("top10_size") for x in d]}


def _mean_of(values) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None

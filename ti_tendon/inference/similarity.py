"""Topological similarity of canonical networks and equivalence classes of
models (paper §IV, Fig. 10); canonical forms: `ti_tendon.inference.canonical`.

Similarity (`similarity`): see docs/canonical.md.  Input nodes are matched to
input nodes and grounded to grounded by their order in the target; the other
nodes (*junctions*) by an optimal assignment of their positions
(`scipy.optimize.linear_sum_assignment`), pairs farther apart than
`JUNCTION_DISTANCE` × the diagonal of the terminals' bounding box left
unmatched; a string is matched when the other network has a string between the
matched images of its two ends.  Score = matched / (matched + missing + extra),
1 for the same network.

Equivalence classes (`equivalence_classes`): models whose canonical forms have
similarity 1 are one *network class* (transitively); models whose reactions
agree on every held-out test within ``agree`` (the largest ``‖R_a − R_b‖ /
‖R_target‖`` over the tests, reactions of all grounded nodes stacked) are one
*function class*.  A function class holding several network classes is what
the paper's Fig. 10 shows: different topologies that behave the same.
"""
from __future__ import annotations

import numpy as np

from ..errors import StudyError
from ..model import Model
from .canonical import canonical_form, reduce_network, roles, solve_tests

JUNCTION_DISTANCE = 0.10  # × diagonal of the terminals' box: farthest junction match
AGREE = 0.05              # function classes: max held-out ‖ΔR‖/‖R_target‖


def similarity(a: Model, b: Model, *, junction_distance: float = JUNCTION_DISTANCE) -> dict:
    """Topological similarity of two canonical networks (see docs/canonical.md).

    ``b`` is the reference (e.g. the target's canonical form): ``missing``
    strings are b's without a counterpart in a, ``extra`` strings are a's without
    one in b.  Returns a dict with ``score`` = matched / (matched + missing +
    extra) in [0, 1] (1: the same network), the counts, the junction matching
    and the threshold used (mm)."""
    from scipy.optimize import linear_sum_assignment

    ia, ga = roles(a)
    ib, gb = roles(b)
    if len(ia) != len(ib) or len(ga) != len(gb):
        raise StudyError(f"cannot compare {a.name!r} and {b.name!r}: different numbers of "
                         "inputs or grounded nodes")
    term_a = [a.node_index(n) for n in ia + ga]
    term_b = [b.node_index(n) for n in ib + gb]
    mapping = dict(zip(term_a, term_b))
    pts = np.concatenate([a.positions[term_a], b.positions[term_b]])
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    thr = junction_distance * diag
    ja = [i for i in range(a.n_user_nodes) if i not in mapping]
    jb = [i for i in range(b.n_user_nodes) if i not in set(term_b)]
    pairs = []
    if ja and jb:
        d = np.linalg.norm(a.positions[ja][:, None] - b.positions[jb][None], axis=2)
        big = 1e6 * (d.sum() + thr + 1.0)          # any match within thr beats none
        rows, cols = linear_sum_assignment(np.where(d <= thr, d, big))
        for r, c in zip(rows, cols):
            if d[r, c] <= thr:
                mapping[ja[r]] = jb[c]
                pairs.append((a.node_names[ja[r]], b.node_names[jb[c]], float(d[r, c])))
    edges_b: dict[tuple[int, int], list[str]] = {}
    for e in b.elements:
        edges_b.setdefault(tuple(sorted(e.nodes)), []).append(e.name)
    matched, extra = [], []
    for e in a.elements:
        u, v = e.nodes
        key = tuple(sorted((mapping.get(u, -1), mapping.get(v, -2))))
        if edges_b.get(key):
            matched.append((e.name, edges_b[key].pop(0)))
        else:
            extra.append(e.name)
    missing = [n for names in edges_b.values() for n in names]
    n_all = len(matched) + len(missing) + len(extra)
    return {"score": len(matched) / n_all if n_all else 1.0,
            "matched": len(matched), "missing": len(missing), "extra": len(extra),
            "matched_strings": [list(m) for m in matched],
            "missing_strings": missing, "extra_strings": extra,
            "junctions": {"matched": [list(p) for p in pairs],
                          "unmatched_a": [a.node_names[i] for i in ja if i not in mapping],
                          "unmatched_b": [b.node_names[j] for j in jb
                                          if j not in set(mapping.values())]},
            "junction_distance_mm": thr}


def target_reference(target, tests) -> Model:
    """The target's canonical form under ``tests`` (the reference of
    `lattice_similarity`; compute it once per test set)."""
    canon, _ = reduce_network(target.model, list(target.inputs), list(target.grounded), tests,
                              check=False)
    return canon


def lattice_similarity(lattice, rest, target, tests, reference: Model | None = None) -> dict:
    """Similarity of a lattice with rest lengths ``rest`` (72,) mm to ``target``,
    both reduced to canonical forms under ``tests`` (T, n_inputs, 3) — for the
    per-test summaries of ``infer`` and ``explore`` (about 0.03 s for 100
    tests).  ``reference``: `target_reference(target, tests)`, if already
    computed.  Returns `similarity`'s score and counts, plus the canonical
    form's string and junction counts; never raises on the lattice: if it has
    no equilibrium under a test, ``score`` is None and ``why`` says so."""
    model = lattice.with_rest_lengths(np.asarray(rest, float))
    names = model.node_names
    try:
        canon, rep = reduce_network(model, [names[i] for i in lattice.input_index],
                                    [names[i] for i in lattice.grounded_index], tests,
                                    check=False)
    except StudyError as exc:
        return {"score": None, "why": str(exc)}
    tcanon = reference if reference is not None else target_reference(target, tests)
    s = similarity(canon, tcanon)
    return {"score": s["score"], "matched": s["matched"], "missing": s["missing"],
            "extra": s["extra"], "strings": canon.n_elements,
            "junctions": rep["counts"]["junctions"]}


# ---- equivalence classes -----------------------------------------------------
def _classes(n: int, linked) -> list[int]:
    """Connected components of the graph on range(n) with edges where
    ``linked(i, j)``; returns a class index per item, classes numbered in order
    of their first member."""
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if linked(i, j):
                parent[find(j)] = find(i)
    labels, out = {}, []
    for i in range(n):
        out.append(labels.setdefault(find(i), len(labels)))
    return out


def equivalence_classes(models, target, tests, heldout, *, agree: float = AGREE,
                        labels=None, progress=None, test_kind: str = "given") -> dict:
    """Group ``models`` (each with ``[lattice]``) into network classes (canonical
    forms under ``tests`` with similarity 1) and function classes (reactions
    agreeing within ``agree`` on every ``heldout`` test, see the module
    docstring).  Returns a dict with, per model, its canonical form, report,
    classes, similarity to the target's canonical form and held-out reaction
    error (``heldout_reaction_error``: max over the held-out tests of
    ‖R − R_target‖/‖R_target‖, all grounded reactions stacked), and the
    classes; canonical Models are under the ``"_canonical"`` key (not JSON)."""
    labels = labels or [m.source or m.name for m in models]
    canons, reports, reacts = [], [], []
    for k, m in enumerate(models):
        if progress:
            progress(f"canonical form {k + 1}/{len(models)}: {labels[k]}")
        c, r = canonical_form(m, target, tests, test_kind=test_kind)
        canons.append(c)
        reports.append(r)
        inputs, grounded = roles(m)
        hres = solve_tests(m, inputs, heldout, tol=1e-8)
        reacts.append(np.asarray(hres.reaction)[:, [m.node_index(n) for n in grounded]])
    tcanon, _ = canonical_form(target.model, target, tests, check=False, test_kind=test_kind)
    tre = target.observe(heldout)
    tnorm = np.linalg.norm(tre.reshape(len(heldout), -1), axis=1)
    n = len(models)
    sim = np.ones((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            sim[i, j] = sim[j, i] = similarity(canons[i], canons[j])["score"]
    dist = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm((reacts[i] - reacts[j]).reshape(len(heldout), -1), axis=1)
            dist[i, j] = dist[j, i] = float((d / tnorm).max())
    net = _classes(n, lambda i, j: sim[i, j] >= 1.0 - 1e-12)
    fun = _classes(n, lambda i, j: dist[i, j] <= agree)
    per = []
    for k in range(n):
        st = similarity(canons[k], tcanon)
        err = np.linalg.norm((reacts[k] - tre).reshape(len(heldout), -1), axis=1) / tnorm
        per.append({"model": labels[k], "network_class": net[k] + 1,
                    "function_class": fun[k] + 1,
                    "strings": canons[k].n_elements,
                    "junctions": reports[k]["counts"]["junctions"],
                    "similarity_to_target": st["score"],
                    "vs_target": {kk: st[kk] for kk in ("matched", "missing", "extra")},
                    "heldout_reaction_error": float(err.max()),
                    "check_max_reaction_difference_N":
                        reports[k]["check"]["max_reaction_difference_N"]})
    fclasses = []
    for f in sorted(set(fun)):
        members = [k for k in range(n) if fun[k] == f]
        nets = sorted({net[k] + 1 for k in members})
        fclasses.append({"function_class": f + 1, "models": [labels[k] for k in members],
                         "network_classes": nets,
                         "equivalent_topologies": len(nets) > 1})
    return {"target": target.name, "n_tests": int(np.asarray(tests).shape[0]),
            "n_heldout": len(heldout), "agree": agree,
            "models": per, "function_classes": fclasses,
            "network_classes": [{"network_class": c + 1,
                                 "models": [labels[k] for k in range(n) if net[k] == c]}
                                for c in sorted(set(net))],
            "similarity": sim.round(6).tolist(), "heldout_difference": dist.tolist(),
            "_canonical": canons, "_target_canonical": tcanon, "_reports": reports}

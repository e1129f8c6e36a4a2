"""Canonical forms of string networks, topological similarity and equivalence
classes (paper §IV, Fig. 10) — the network an inferred lattice stands for.

An inferred model is a 5 x 5 lattice of 72 links, most of them slack.  Its
*canonical form* under a set of tests is the smallest string network that
behaves the same under those tests: the reverse of the paper's Fig. 10
equivalence operators (a 1-D chain ↔ one string; parallel strings ↔ one).

Reduction (`reduce_network`), on the equilibria of the model under every test
(solved with tolerance `SOLVE_TOL` × the largest load):

1. *Slack strings.*  A string is taut in a test when its tension exceeds
   `SLACK_REL` × the largest tension of that test (and is positive); a string
   taut in no test is removed.  A string taut in some tests only is kept.
2. *Series chains.*  A free, unloaded node (not an input, not grounded) with
   exactly two strings, taut in exactly the same tests and balancing each
   other at the node in every test where they are taut — their net force
   ``|T₁u₁ + T₂u₂|`` (u: unit vectors from the node to its two neighbours) at
   most `SERIES_FORCE_FACTOR` × the solve's force tolerance plus the tension of
   the strings removed at that node, i.e. equal tension and collinear to what
   the equilibrium resolves (``|u₁ + u₂| ≲ tol/T``) — is removed and its
   two strings become one: ``L0 = L0₁ + L0₂`` and series compliance
   ``L0/(E·A) = L0₁/(E₁A₁) + L0₂/(E₂A₂)``; the merged string keeps the first
   string's area and gets the equivalent modulus.  This is exact for the linear
   law: a taut chain whose middle node is frictionless and unloaded is straight
   with one tension, and a slack one stays slack as one string
   (``|a − b| ≤ |a − m| + |m − b| ≤ L0₁ + L0₂``).  The balance check is a
   numerical guard; a chain that fails it is kept and the report says why.
   (A fixed geometric bound, ``|u₁ + u₂| ≤ 1e-6``, refused chains in 5 of 19
   real best models: lightly loaded chains kink by residual/T ≈ 1e-6–1e-5.)
3. *Parallel strings* between the same two nodes merge when that is exact:
   equal rest lengths (``E·A`` adds; exact under any load), or both taut in the
   same tests (then, on those tests, ``T = Σ E_iA_i/L0_i · L − Σ E_iA_i``, one
   linear string with ``E·A = Σ E_iA_i`` and ``L0 = Σ E_iA_i / Σ (E_iA_i/L0_i)``;
   exact where both are taut, *not* for loads that would tighten one only).  The
   merged string's area is the sum of the areas.  Pairs taut in different tests
   are kept apart.
4. Steps 2–3 repeat until nothing changes; then free nodes left with no string
   are removed.  Input and grounded nodes are always kept, with their names.

Kept strings keep their names; a merged string is named after its members
(``a+b`` in series, ``a|b`` in parallel).  The canonical model's node positions
of its junctions are their mean equilibrium positions over the tests in which
the node has a taut string (where it sits when loaded, not the lattice's rest
grid point); input and grounded nodes keep the model's positions.  It has
no loads, and ``[lattice]`` names its inputs and grounded nodes (with
``canonical = true``), so `canonical_form` applies to it again and gives it
back.  The reduction is checked: the canonical model is solved cold under every
test and its reactions and input-node positions are compared with the model's
(``report["check"]``).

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

from pathlib import Path

import numpy as np

from ..errors import ModelError, StudyError
from ..model import STRING, Model, ModelBuilder
from .loads import nodal_loads
from .streams import canonical_heldout, canonical_tests

SOLVE_TOL = 1e-9          # × the largest load: the equilibria the reduction reads
SOLVE_MAX_ITER = 400_000
SLACK_REL = 1e-6          # taut: tension > SLACK_REL × the test's largest tension
SERIES_FORCE_FACTOR = 10  # series pair's net force at its node ≤ this × the solve tolerance
EQUAL_REST_REL = 1e-12    # parallel strings with rest lengths equal to this are merged
JUNCTION_DISTANCE = 0.10  # × diagonal of the terminals' box: farthest junction match
AGREE = 0.05              # function classes: max held-out ‖ΔR‖/‖R_target‖
CHECK_REL = 1e-5          # reproduction check passes below this × the largest reaction


# ---- roles and tests ---------------------------------------------------------
def roles(model: Model) -> tuple[list[str], list[str]]:
    """(inputs, grounded) node names of a model: from ``[lattice]`` (as ``infer``,
    ``explore`` and `canonical_form` write it) or, for a target file, from
    ``[inference]``.  Raises `StudyError` if neither names them."""
    for key in ("lattice", "inference"):
        sec = model.extras.get(key)
        if isinstance(sec, dict) and "inputs" in sec and "grounded" in sec:
            inputs, grounded = sec["inputs"], sec["grounded"]
            if not (isinstance(inputs, list) and isinstance(grounded, list)
                    and all(isinstance(n, str) for n in inputs + grounded)):
                raise ModelError(f"[{key}] inputs and grounded must be lists of node names",
                                 model.source)
            return list(inputs), list(grounded)
    raise StudyError(f"{model.source or model.name}: has no [lattice] section naming its "
                     "inputs and grounded nodes (infer writes one into its best models; a "
                     "target file's [inference] also works)")


def check_network(model: Model, inputs, grounded) -> None:
    """Refuse what the reduction does not cover: rods, bones, segmented strings,
    plane-held nodes; unknown, fixed or duplicate inputs; grounded nodes that are
    not exactly the model's fixed nodes.  Raises `StudyError`."""
    where = model.source or model.name
    for e in model.elements:
        if e.kind != STRING or e.segments != 1:
            raise StudyError(f"{where}: element {e.name!r}: canonical forms cover networks of "
                             "single-segment strings only (no rods, bones or segments)")
    if np.any(model.plane_normal != 0):
        raise StudyError(f"{where}: canonical forms do not cover plane-held nodes")
    names = set(model.node_names)
    for n in inputs + grounded:
        if n not in names:
            raise StudyError(f"{where}: [lattice] names node {n!r}, which the model lacks")
    if len(set(inputs + grounded)) != len(inputs) + len(grounded):
        raise StudyError(f"{where}: [lattice] inputs and grounded nodes must be distinct")
    fixed = {model.node_names[i] for i in np.nonzero(model.fixed)[0]}
    if set(grounded) != fixed:
        raise StudyError(f"{where}: [lattice] grounded nodes {sorted(grounded)} are not the "
                         f"model's fixed nodes {sorted(fixed)}")
    if fixed & set(inputs):
        raise StudyError(f"{where}: an input node is fixed")


def check_matches_target(model: Model, inputs, grounded, target) -> None:
    """The model's inputs and grounded nodes must be the target's: the same
    number, at the same positions (to 1e-6 × the target's size).  `StudyError`."""
    where = model.source or model.name
    if len(inputs) != target.n_inputs or len(grounded) != target.n_grounded:
        raise StudyError(f"{where}: has {len(inputs)} input(s) and {len(grounded)} grounded "
                         f"node(s), target {target.name!r} has {target.n_inputs} and "
                         f"{target.n_grounded}")
    size = float(np.ptp(target.model.positions, axis=0).max())
    for kind, mine, theirs in (("input", inputs, target.inputs),
                               ("grounded node", grounded, target.grounded)):
        for a, b in zip(mine, theirs):
            pa = model.positions[model.node_index(a)]
            pb = target.model.positions[target.model.node_index(b)]
            if np.linalg.norm(pa - pb) > 1e-6 * size:
                raise StudyError(f"{where}: {kind} {a!r} at {pa.round(6).tolist()} is not at "
                                 f"target {target.name!r}'s {kind} {b!r} at "
                                 f"{pb.round(6).tolist()}")


def _loads(model: Model, inputs, tests) -> np.ndarray:
    return nodal_loads(tests, [model.node_index(n) for n in inputs], model.n_user_nodes)


def _solve(model: Model, inputs, tests, tol=SOLVE_TOL):
    from ..solver import solve
    return solve(model, loads=_loads(model, inputs, tests), tol=tol, max_iter=SOLVE_MAX_ITER)


# ---- the reduction -----------------------------------------------------------
def reduce_network(model: Model, inputs, grounded, tests, *, name: str | None = None,
                   extras: dict | None = None, check: bool = True):
    """Canonical form of ``model`` under ``tests`` (T, n_inputs, 3) N, forces on
    ``inputs`` in order (see the module docstring).

    Returns ``(canonical Model, report dict)``.  The report lists the removed
    strings and nodes and the merges with their reasons, the kept strings with
    the number of tests they are taut in, and (``check=True``) the worst
    differences between the canonical model and ``model`` in grounded reactions
    (N) and input-node positions (mm) over the tests.  Raises `StudyError` if
    ``model`` does not reach equilibrium under a test."""
    inputs, grounded = list(inputs), list(grounded)
    check_network(model, inputs, grounded)
    tests = np.asarray(tests, float).reshape(-1, len(inputs), 3)
    if tests.shape[0] == 0:
        raise StudyError("no tests to build a canonical form on")
    res = _solve(model, inputs, tests)
    if not res.converged.all():
        k = int(np.nonzero(~res.converged)[0][0])
        why = res.diagnostics(k).get("why", "no equilibrium found")
        raise StudyError(f"{model.source or model.name}: does not reach equilibrium under "
                         f"test {k + 1} {tests[k, :, :2].round(4).tolist()}: {why}")
    ten = np.asarray(res.tension, float)                       # (T, E)
    pos = np.asarray(res.positions, float)[:, :model.n_user_nodes]
    tmax = ten.max(axis=1, keepdims=True)
    taut = (ten > 0) & (ten > SLACK_REL * tmax)
    names = model.node_names
    keep_nodes = set(inputs) | set(grounded)

    strings = {}
    removed, merged, notes = [], [], []
    for k, e in enumerate(model.elements):
        rec = dict(name=e.name, a=e.nodes[0], b=e.nodes[1], L0=float(e.rest_length),
                   EA=float(e.modulus * e.area), area=float(e.area), taut=taut[:, k].copy(),
                   tension=ten[:, k].copy(), members=[e.name])
        if not rec["taut"].any():
            removed.append({"string": e.name, "why": "slack in every test",
                            "max_tension_N": float(ten[:, k].max())})
        else:
            strings[e.name] = rec
    protected = {model.node_index(n) for n in keep_nodes}
    # what may unbalance a series pair at its node: the solver's residual and the
    # (sub-threshold) tension of strings removed there, per test (T, N), N
    allowed = np.repeat(SERIES_FORCE_FACTOR * np.asarray(res.tolerance, float)[:, None],
                        model.n_user_nodes, axis=1)
    for r in removed:
        e = model.elements[model.element_index(r["string"])]
        for i in e.nodes:
            allowed[:, i] += ten[:, model.element_index(r["string"])]
    refused = set()           # series nodes already refused (reported once)
    changed = True
    while changed:
        changed = False
        # -- series chains
        incident: dict[int, list[str]] = {}
        for s in strings.values():
            incident.setdefault(s["a"], []).append(s["name"])
            incident.setdefault(s["b"], []).append(s["name"])
        for m, here in sorted(incident.items()):
            if m in protected or len(here) != 2 or m in refused:
                continue
            s1, s2 = strings[here[0]], strings[here[1]]
            a = s1["b"] if s1["a"] == m else s1["a"]
            b = s2["b"] if s2["a"] == m else s2["a"]
            why = _series_refusal(s1, s2, a, b, m, pos, allowed[:, m])
            if why:
                refused.add(m)
                notes.append({"node": names[m], "strings": [s1["name"], s2["name"]],
                              "not_merged": why})
                continue
            L0 = s1["L0"] + s2["L0"]
            EA = L0 / (s1["L0"] / s1["EA"] + s2["L0"] / s2["EA"])
            new = dict(name=f"{s1['name']}+{s2['name']}", a=a, b=b, L0=L0, EA=EA,
                       area=s1["area"], taut=s1["taut"].copy(),
                       tension=0.5 * (s1["tension"] + s2["tension"]),
                       members=s1["members"] + s2["members"])
            del strings[s1["name"]], strings[s2["name"]]
            strings[new["name"]] = new
            merged.append({"string": new["name"], "kind": "series", "node": names[m],
                           "members": new["members"], "rest_length": L0, "EA": EA,
                           "why": "free unloaded node with two strings, taut together, "
                                  "balancing each other (equal tension, collinear) in "
                                  "every taut test"})
            changed = True
            break                       # incidences changed: rebuild them
        if changed:
            continue
        # -- parallel strings
        by_pair: dict[tuple[int, int], list[str]] = {}
        for s in strings.values():
            by_pair.setdefault(tuple(sorted((s["a"], s["b"]))), []).append(s["name"])
        for pair, here in sorted(by_pair.items()):
            if len(here) < 2:
                continue
            for i in range(len(here)):
                for j in range(i + 1, len(here)):
                    s1, s2 = strings[here[i]], strings[here[j]]
                    equal = abs(s1["L0"] - s2["L0"]) <= EQUAL_REST_REL * max(s1["L0"], s2["L0"])
                    same = bool(np.array_equal(s1["taut"], s2["taut"]))
                    if not (equal or same):
                        continue
                    EA = s1["EA"] + s2["EA"]
                    L0 = s1["L0"] if equal else EA / (s1["EA"] / s1["L0"] + s2["EA"] / s2["L0"])
                    new = dict(name=f"{s1['name']}|{s2['name']}", a=s1["a"], b=s1["b"], L0=L0,
                               EA=EA, area=s1["area"] + s2["area"],
                               taut=s1["taut"] | s2["taut"], tension=s1["tension"] + s2["tension"],
                               members=s1["members"] + s2["members"])
                    del strings[s1["name"]], strings[s2["name"]]
                    strings[new["name"]] = new
                    merged.append({"string": new["name"], "kind": "parallel",
                                   "members": new["members"], "rest_length": L0, "EA": EA,
                                   "exact": "under any load" if equal else "on these tests",
                                   "why": ("equal rest lengths: E·A adds" if equal else
                                           "taut in the same tests: one linear law there")})
                    changed = True
                    break
                if changed:
                    break
            if changed:
                break

    used = {s["a"] for s in strings.values()} | {s["b"] for s in strings.values()}
    series_nodes = {m["node"] for m in merged if m["kind"] == "series"}
    removed_nodes = []
    for i, n in enumerate(names):
        if i in used or i in protected:
            continue
        removed_nodes.append({"node": n, "why": ("inside a series chain" if n in series_nodes
                                                 else "no string left")})
    # positions: mean equilibrium over the tests where the node has a taut string
    node_taut = np.zeros((tests.shape[0], model.n_user_nodes), bool)
    for k, e in enumerate(model.elements):
        node_taut[:, e.nodes[0]] |= taut[:, k]
        node_taut[:, e.nodes[1]] |= taut[:, k]
    kept = [i for i in range(model.n_user_nodes) if i in used or i in protected]
    b = ModelBuilder(name or f"{model.name} (canonical)")
    for i in kept:
        if i in protected or not node_taut[:, i].any():
            p = model.positions[i]
        else:
            p = pos[node_taut[:, i], i].mean(axis=0)
        b.add_node(names[i], p.tolist(), fixed=bool(model.fixed[i]))
    order = sorted(strings.values(), key=lambda s: min(model.element_index(m)
                                                       for m in s["members"]))
    for s in order:
        b.add_string(s["name"], names[s["a"]], names[s["b"]], modulus=s["EA"] / s["area"],
                     area=s["area"], rest_length=s["L0"])
    b.extras["lattice"] = {"canonical": True, "inputs": inputs, "grounded": grounded,
                           **(extras or {})}
    canon = b.finalize()

    report = {
        "model": model.source or model.name,
        "n_tests": int(tests.shape[0]),
        "tests": tests.round(12).tolist(),
        "thresholds": {"solve_tol": SOLVE_TOL, "slack_rel": SLACK_REL,
                       "series_force_factor": SERIES_FORCE_FACTOR},
        "counts": {"strings_in": model.n_elements, "strings_removed": len(removed),
                   "merges": len(merged), "strings_out": canon.n_elements,
                   "nodes_in": model.n_user_nodes, "nodes_out": canon.n_user_nodes,
                   "junctions": canon.n_user_nodes - len(inputs) - len(grounded)},
        "removed_strings": removed,
        "removed_nodes": removed_nodes,
        "merged": merged,
        "not_merged": notes,
        "strings": [{"string": s["name"], "nodes": [names[s["a"]], names[s["b"]]],
                     "rest_length": s["L0"], "EA": s["EA"], "members": s["members"],
                     "taut_in_tests": int(s["taut"].sum())} for s in order],
    }
    if check:
        report["check"] = reproduction_check(model, canon, inputs, grounded, tests, res)
    return canon, report


def _series_refusal(s1, s2, a, b, m, pos, allowed) -> str:
    """Why a two-string node ``m`` cannot be merged away ('' if it can):
    ``pos`` (T, N, 3) equilibria, ``allowed`` (T,) N the largest net force the
    pair may leave at ``m`` in each test."""
    if a == b:
        return "both strings go to the same node"
    if not np.array_equal(s1["taut"], s2["taut"]):
        return "the two strings are taut in different tests"
    t = s1["taut"]
    u1 = pos[:, a] - pos[:, m]
    u2 = pos[:, b] - pos[:, m]
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 /= np.linalg.norm(u2, axis=1, keepdims=True)
    net = np.linalg.norm(s1["tension"][:, None] * u1 + s2["tension"][:, None] * u2, axis=1)
    bad = t & (net > allowed)
    if bad.any():
        k = int(np.argmax(np.where(bad, net / np.maximum(allowed, 1e-300), 0)))
        kink = float(np.linalg.norm(u1[k] + u2[k]))
        return (f"the two strings do not balance in test {k + 1}: net force {net[k]:.3g} N "
                f"> {allowed[k]:.3g} N (tensions {s1['tension'][k]:.6g} and "
                f"{s2['tension'][k]:.6g} N, |u1 + u2| = {kink:.3g})")
    return ""


def reproduction_check(model: Model, canon: Model, inputs, grounded, tests, res=None) -> dict:
    """Solve ``canon`` cold under ``tests`` and compare with ``model`` (solved
    here unless its `Result` ``res`` is given): worst differences in the
    grounded nodes' reactions (N, and relative to the largest reaction) and the
    input nodes' positions (mm), per test and overall."""
    res = res if res is not None else _solve(model, inputs, tests)
    cres = _solve(canon, inputs, tests)
    gi = [model.node_index(n) for n in grounded]
    gc = [canon.node_index(n) for n in grounded]
    ii = [model.node_index(n) for n in inputs]
    ic = [canon.node_index(n) for n in inputs]
    dr = np.linalg.norm(res.reaction[:, gi] - cres.reaction[:, gc], axis=2).max(axis=1)
    dp = np.linalg.norm(res.positions[:, ii] - cres.positions[:, ic], axis=2).max(axis=1)
    rmax = float(np.linalg.norm(res.reaction[:, gi], axis=2).max())
    worst = float(dr.max())
    ok = bool(cres.converged.all()) and worst <= CHECK_REL * max(rmax, 1e-300)
    return {"converged": bool(cres.converged.all()),
            "max_reaction_difference_N": worst,
            "max_reaction_difference_rel": worst / rmax if rmax > 0 else 0.0,
            "max_input_position_difference_mm": float(dp.max()),
            "per_test_reaction_difference_N": dr.tolist(),
            "per_test_input_position_difference_mm": dp.tolist(),
            "largest_reaction_N": rmax, "passed": ok,
            "criterion": f"canonical converged and reaction difference ≤ {CHECK_REL:g} × "
                         "the largest reaction"}


def canonical_form(model: Model, target, tests="systematic", *, n_tests: int | None = None,
                   seed: int = 0, check: bool = True, test_kind: str = "given"):
    """The canonical form of ``model`` (a model with ``[lattice]``, or a target's
    model with ``[inference]``) under ``target``'s tests.

    ``tests``: "systematic" | "random" | None (the target's default kind) or an
    array (T, n_inputs, 3) of force sets (N), described in the report and the
    file as ``test_kind``; ``n_tests``, ``seed``: see `ti_tendon.inference.streams.canonical_tests`.  Returns ``(canonical Model, report)`` (see
    `reduce_network`); raises `StudyError` / `ModelError` on bad input, before
    any solve."""
    inputs, grounded = roles(model)
    check_network(model, inputs, grounded)
    check_matches_target(model, inputs, grounded, target)
    if tests is None or isinstance(tests, str):
        kind = tests
        forces = canonical_tests(target, kind, n_tests, seed)
        kind = kind or target.default_tests
    else:
        forces, kind = np.asarray(tests, float).reshape(-1, target.n_inputs, 3), test_kind
    stem = Path(model.source).stem if model.source else model.name
    canon, report = reduce_network(
        model, inputs, grounded, forces, name=f"{stem} canonical", check=check,
        extras={"target": target.name, "tests": kind, "n_tests": int(forces.shape[0]),
                **({"seed": int(seed)} if kind == "random" else {}), "source": stem})
    report.update(target=target.name, test_kind=kind, seed=int(seed))
    return canon, report


def canonical_text(canon: Model, report: dict) -> str:
    """The canonical model as a model file, with a header summarising the reduction."""
    from ..io import model_to_toml
    c, chk = report["counts"], report.get("check")
    head = (f"Canonical form of {report['model']} under {report['n_tests']} "
            f"{report.get('test_kind', '')} test(s) of target {report.get('target', '?')}.\n"
            f"{c['strings_in']} strings -> {c['strings_removed']} removed (slack in every "
            f"test), {c['merges']} merge(s) -> {c['strings_out']} strings, "
            f"{c['junctions']} junction(s).\n")
    if chk:
        head += (f"Check: worst reaction difference {chk['max_reaction_difference_N']:.3g} N "
                 f"({chk['max_reaction_difference_rel']:.3g} of the largest), input "
                 f"positions {chk['max_input_position_difference_mm']:.3g} mm.\n")
    head += ("Written by ti-tendon canonical; no [[loads]]: add your own. [lattice] names the "
             "inputs and grounded nodes.\nJunction positions: mean equilibrium under the tests.")
    return model_to_toml(canon, header=head)


# ---- similarity --------------------------------------------------------------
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
    ‖R − R_target‖/‖R_target‖, all grounded reactions stacked), and the classes; canonical Models are under
    the ``"_canonical"`` key (not JSON)."""
    labels = labels or [m.source or m.name for m in models]
    canons, reports, reacts = [], [], []
    for k, m in enumerate(models):
        if progress:
            progress(f"canonical form {k + 1}/{len(models)}: {labels[k]}")
        c, r = canonical_form(m, target, tests, test_kind=test_kind)
        canons.append(c)
        reports.append(r)
        inputs, grounded = roles(m)
        hres = _solve(m, inputs, heldout, tol=1e-8)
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


def _taut_tension(result) -> np.ndarray:
    """Tensions of network 0, zero where slack by the reduction's rule."""
    ten = np.array(result.tension[0], float)
    ten[ten <= SLACK_REL * ten.max(initial=0.0)] = 0.0
    return ten


def _draw_canonical(ax, m, result, tmax, display_test, title):
    """One network at equilibrium (``result``, network 0) with its junctions
    dotted; tensions at or below `SLACK_REL` × the largest are drawn slack (an
    unloaded dangling cluster carries residual-level tension, ~1e-10 N)."""
    from .draw import draw_network

    inputs, grounded = roles(m)
    ii = [m.node_index(n) for n in inputs]
    gi = [m.node_index(n) for n in grounded]
    ten = _taut_tension(result)
    draw_network(ax, result.positions[0], m.ends, ten, fixed=gi, inputs=ii,
                 forces=display_test, tension_max=tmax)
    junc = [i for i in range(m.n_user_nodes) if i not in set(ii) | set(gi)]
    held = set(m.ends[ten > 0].ravel().tolist())   # on a taut string now
    shown = [i for i in junc if i in held]
    if shown:
        p = result.positions[0][shown]
        ax.plot(p[:, 0], p[:, 1], ".", color="0.25", ms=5, zorder=6)
    ax.set_title(title, fontsize=8)
    return junc


def fig_canonical(path, model, canon, tcanon, target, display_test, sim) -> None:
    """Three panels under ``display_test``: the model (a lattice: every taut link),
    its canonical form, and the target's canonical form, with the similarity."""
    from .draw import _mpl, _save

    plt = _mpl()
    nets = [model, canon, tcanon]
    solved = [_solve(m, roles(m)[0], np.asarray(display_test)[None], tol=1e-8) for m in nets]
    tmax = max(float(r.tension[0].max(initial=0)) for r in solved)
    box = np.ptp(target.box, axis=0)
    h = 3.2 * (box[1] + 0.24 * box.max()) / (box[0] + 0.24 * box.max()) + 0.8
    fig, axes = plt.subplots(1, 3, figsize=(9.6, h))
    taut = int((_taut_tension(solved[0]) > 0).sum())
    _draw_canonical(axes[0], model, solved[0], tmax, display_test,
                    f"model: {model.n_elements} strings, {taut} taut\nunder this test")
    j = _draw_canonical(axes[1], canon, solved[1], tmax, display_test, "")
    axes[1].set_title(f"canonical form: {canon.n_elements} strings,\n{len(j)} junctions; "
                      f"similarity {sim['score']:.2f}", fontsize=8)
    jt = _draw_canonical(axes[2], tcanon, solved[2], tmax, display_test, "")
    axes[2].set_title(f"target {target.name!r} (canonical): {tcanon.n_elements} strings,\n"
                      f"{len(jt)} junctions; {sim['matched']} matched, {sim['missing']} "
                      f"missing, {sim['extra']} extra", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def fig_similarity(path, groups: dict) -> None:
    """Per model, in the order given (e.g. the best model after 1..N tests):
    similarity to the target's canonical form and held-out reaction error,
    the points numbered by network class."""
    from .draw import _mpl, _save

    plt = _mpl()
    per = groups["models"]
    x = np.arange(1, len(per) + 1)
    sim = [m["similarity_to_target"] for m in per]
    err = [m["heldout_reaction_error"] for m in per]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * len(per) + 2.5), 3.6))
    ax.plot(x, sim, "o-", color="tab:green", label="similarity to the target (left)")
    for xi, si, m in zip(x, sim, per):
        ax.annotate(str(m["network_class"]), (xi, si), textcoords="offset points",
                    xytext=(0, 6), ha="center", fontsize=7, color="tab:green")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("topological similarity")
    ax2 = ax.twinx()
    ax2.plot(x, err, "s--", color="tab:red", ms=4,
             label="held-out max |ΔR|/|R_target| (right)")
    ax2.set_ylim(0, max(max(err) * 1.15, 1e-3))
    ax2.set_ylabel("held-out reaction error")
    ax.set_xticks(x)
    ax.set_xticklabels([m["model"] for m in per], rotation=35, ha="right", fontsize=7)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="upper right")
    ax.set_title(f"{groups['target']}: canonical forms vs the target's (numbers: network "
                 "class)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def fig_equivalent(path, groups: dict, target, display_test) -> None:
    """The canonical forms side by side, ordered by function class then network
    class, each at equilibrium under ``display_test`` (n_inputs, 3) with tension
    as colour intensity; the target's canonical form first."""
    from .draw import _mpl, _save

    plt = _mpl()
    canons = groups["_canonical"]
    per = groups["models"]
    order = sorted(range(len(canons)), key=lambda k: (per[k]["function_class"],
                                                       per[k]["network_class"], k))
    panels = [("target (canonical)", groups["_target_canonical"], None)] + [
        (per[k]["model"], canons[k], per[k]) for k in order]
    ncol = min(len(panels), 5)
    nrow = -(-len(panels) // ncol)
    box = np.ptp(target.box, axis=0)
    h = 3.0 * (box[1] + 0.24 * box.max()) / (box[0] + 0.24 * box.max()) + 0.9
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, h * nrow), squeeze=False)
    solved = []
    for _, m, _ in panels:
        inputs, _g = roles(m)
        solved.append(_solve(m, inputs, np.asarray(display_test)[None], tol=1e-8))
    tmax = max(float(r.tension[0].max(initial=0)) for r in solved)
    for ax in axes.flat:
        ax.axis("off")
    for k, ((label, m, info), r) in enumerate(zip(panels, solved)):
        ax = axes.flat[k]
        ax.axis("on")
        junc = _draw_canonical(ax, m, r, tmax, display_test, "")
        short = label if len(label) <= 34 else "…" + label[-33:]
        if info is None:
            title = f"{short}\n{m.n_elements} strings, {len(junc)} junctions"
        else:
            title = (f"{short}\nnetwork {info['network_class']} · function "
                     f"{info['function_class']} · {m.n_elements} strings\n"
                     f"similarity {info['similarity_to_target']:.2f} · held-out "
                     f"|ΔR|/|R| ≤ {info['heldout_reaction_error']:.3f}")
        ax.set_title(title, fontsize=7.5)
    fig.suptitle(f"{target.name}: canonical forms by function class (agree ≤ "
                 f"{groups['agree']:g} on {groups['n_heldout']} held-out tests) and network "
                 "class (similarity 1)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


# ---- the command line (``ti-tendon canonical``; the CLI only parses) -----------
def _out_file(path, what) -> Path:
    p = Path(path)
    if p.is_dir():
        raise StudyError(f"{path}: is a folder, give a file name for {what}")
    if not p.resolve().parent.is_dir():
        raise StudyError(f"{path}: folder does not exist")
    return p


def _load(path):
    from ..io import load_model
    from .targets import target_path
    return load_model(target_path(path))


def _labels(paths) -> list[str]:
    """Shortest distinct path suffixes (run1/best_after_test_09 vs run2/...)."""
    parts = [Path(p).with_suffix("").parts for p in paths]
    for k in range(1, max(len(p) for p in parts) + 1):
        labels = ["/".join(p[-k:]) for p in parts]
        if len(set(labels)) == len(labels):
            return labels
    return [str(p) for p in paths]


def main(args) -> int:
    """``ti-tendon canonical`` (see docs/canonical.md).  Every input mistake
    raises an `InputError` subclass before any solve."""
    import sys

    from ..io import write_atomic, write_json
    from .targets import load_target

    if (args.model is None) == (not args.group):
        raise StudyError("give one MODEL.toml, or --group FILES... (not both)")
    target = load_target(args.target)
    if args.group:
        return _main_group(args, target)
    if args.out is None:
        raise StudyError("--out CANON.toml is required (where to write the canonical form)")
    out = _out_file(args.out, "--out")
    js = _out_file(args.json, "--json") if args.json else None
    fig = _out_file(args.fig, "--fig") if getattr(args, "fig", None) else None
    model = _load(args.model)
    inputs, grounded = roles(model)
    check_network(model, inputs, grounded)
    check_matches_target(model, inputs, grounded, target)
    tests = canonical_tests(target, args.tests, args.n_tests, args.seed)
    kind = args.tests or target.default_tests
    canon, report = canonical_form(model, target, tests, seed=args.seed, test_kind=kind)
    tcanon, _ = canonical_form(target.model, target, tests, check=False, test_kind=kind)
    sim = similarity(canon, tcanon)
    report["similarity_to_target"] = sim
    write_atomic(out, canonical_text(canon, report))
    if fig:
        fig_canonical(fig, model, canon, tcanon, target, tests[0], sim)
    if js:
        write_json(js, report)
    c, chk = report["counts"], report["check"]
    print(f"{args.model}: {c['strings_in']} strings, {c['strings_removed']} slack in all "
          f"{report['n_tests']} tests, {c['merges']} merged -> {c['strings_out']} strings, "
          f"{c['junctions']} junction(s); check: reactions within "
          f"{chk['max_reaction_difference_N']:.3g} N, input positions within "
          f"{chk['max_input_position_difference_mm']:.3g} mm; similarity to the target's "
          f"canonical form {sim['score']:.3f} ({sim['matched']} matched, {sim['missing']} "
          f"missing, {sim['extra']} extra strings); wrote {out}")
    if not chk["passed"]:
        print(f"ti-tendon: the canonical form does NOT reproduce the model "
              f"({chk['criterion']})", file=sys.stderr)
        return 3
    return 0


def _main_group(args, target) -> int:
    import sys

    from ..io import write_atomic, write_json

    out = Path(args.out) if args.out else Path("results") / f"equivalent-{target.name}"
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: is a file, --out names a folder in --group mode")
    models = [_load(p) for p in args.group]
    for m in models:
        inputs, grounded = roles(m)
        check_network(m, inputs, grounded)
        check_matches_target(m, inputs, grounded, target)
    tests = canonical_tests(target, args.tests, args.n_tests, args.seed)
    held = canonical_heldout(target, args.held_out, args.seed)
    labels = _labels(args.group)
    groups = equivalence_classes(models, target, tests, held, agree=args.agree, labels=labels,
                                 progress=lambda msg: print(msg, file=sys.stderr),
                                 test_kind=args.tests or target.default_tests)
    out.mkdir(parents=True, exist_ok=True)
    for k, (c, r) in enumerate(zip(groups["_canonical"], groups["_reports"])):
        write_atomic(out / f"canonical_{k + 1:02d}.toml", canonical_text(c, r))
    fig_equivalent(out / "fig_equivalent.png", groups, target, tests[0])
    fig_similarity(out / "fig_similarity.png", groups)
    write_json(out / "classes.json", {k: v for k, v in groups.items() if not k.startswith("_")})
    print(f"{target.name}: {len(models)} models, canonical forms on {len(tests)} tests, "
          f"function classes: agree within {args.agree:g} on {len(held)} held-out tests")
    for fc in groups["function_classes"]:
        tag = " (different topologies, same function)" if fc["equivalent_topologies"] else ""
        print(f"function class {fc['function_class']}{tag}:")
        for info in groups["models"]:
            if info["function_class"] == fc["function_class"]:
                print(f"  network {info['network_class']:>2}  {info['strings']:>2} strings "
                      f"{info['junctions']:>2} junctions  similarity to target "
                      f"{info['similarity_to_target']:.3f}  held-out max |dR|/|R| "
                      f"{info['heldout_reaction_error']:.4f}  {info['model']}")
    print(f"wrote {out / 'fig_equivalent.png'}, {out / 'fig_similarity.png'}, "
          f"{out / 'classes.json'} and the canonical forms")
    return 0

"""Canonical forms of string networks (paper §IV, Fig. 10) — the network an
inferred lattice stands for.  Similarity and equivalence classes:
`ti_tendon.inference.similarity`; the ``ti-tendon canonical`` command:
`ti_tendon.studies.canonical`.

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
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ModelError, StudyError
from ..builder import ModelBuilder
from ..model import STRING, Model
from .loads import nodal_loads
from .streams import canonical_tests

SOLVE_TOL = 1e-9          # × the largest load: the equilibria the reduction reads
SOLVE_MAX_ITER = 400_000
SLACK_REL = 1e-6          # taut: tension > SLACK_REL × the test's largest tension
SERIES_FORCE_FACTOR = 10  # series pair's net force at its node ≤ this × the solve tolerance
EQUAL_REST_REL = 1e-12    # parallel strings with rest lengths equal to this are merged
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


def solve_tests(model: Model, inputs, tests, tol=SOLVE_TOL):
    """The `Result` of ``model`` under tests (T, n_inputs, 3) N on the nodes
    named ``inputs``, to ``tol`` × the largest load."""
    from ..solver import solve
    loads = nodal_loads(tests, [model.node_index(n) for n in inputs], model.n_user_nodes)
    return solve(model, loads=loads, tol=tol, max_iter=SOLVE_MAX_ITER)


# ---- the reduction -----------------------------------------------------------
def _equilibria(model: Model, inputs, tests):
    """The model's equilibria under every test: ``(res, tension (T, E) N,
    user-node positions (T, N, 3) mm, taut (T, E) bool)``.  `StudyError` if a
    test has no equilibrium."""
    res = solve_tests(model, inputs, tests)
    if not res.converged.all():
        k = int(np.nonzero(~res.converged)[0][0])
        why = res.diagnostics(k).get("why", "no equilibrium found")
        raise StudyError(f"{model.source or model.name}: does not reach equilibrium under "
                         f"test {k + 1} {tests[k, :, :2].round(4).tolist()}: {why}")
    ten = np.asarray(res.tension, float)
    pos = np.asarray(res.positions, float)[:, :model.n_user_nodes]
    tmax = ten.max(axis=1, keepdims=True)
    taut = (ten > 0) & (ten > SLACK_REL * tmax)
    return res, ten, pos, taut


def _drop_slack(model: Model, ten, taut):
    """Step 1: ``(strings, removed)`` — a record per string taut in some test
    (name → its ends, L0 mm, E·A N, area mm², taut and tension per test,
    members), and the report entries of the strings slack in every test."""
    strings, removed = {}, []
    for k, e in enumerate(model.elements):
        rec = dict(name=e.name, a=e.nodes[0], b=e.nodes[1], L0=float(e.rest_length),
                   EA=float(e.modulus * e.area), area=float(e.area), taut=taut[:, k].copy(),
                   tension=ten[:, k].copy(), members=[e.name])
        if not rec["taut"].any():
            removed.append({"string": e.name, "why": "slack in every test",
                            "max_tension_N": float(ten[:, k].max())})
        else:
            strings[e.name] = rec
    return strings, removed


def _allowed_imbalance(model: Model, res, ten, removed) -> np.ndarray:
    """(T, N) N: what may unbalance a series pair at its node — the solver's
    residual and the (sub-threshold) tension of strings removed there."""
    allowed = np.repeat(SERIES_FORCE_FACTOR * np.asarray(res.tolerance, float)[:, None],
                        model.n_user_nodes, axis=1)
    for r in removed:
        e = model.elements[model.element_index(r["string"])]
        for i in e.nodes:
            allowed[:, i] += ten[:, model.element_index(r["string"])]
    return allowed


def _merge_one_series(strings, protected, refused, pos, allowed, names, merged, notes) -> bool:
    """Step 2, once: merge the first two-string free node that may go (see the
    module docstring); a refused node is noted once in ``notes`` and kept in
    ``refused``.  True if a merge happened (incidences changed)."""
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
        return True
    return False


def _merge_one_parallel(strings, merged) -> bool:
    """Step 3, once: merge the first pair of strings between the same two nodes
    whose merge is exact (equal rest lengths, or taut in the same tests).  True
    if a merge happened."""
    by_pair: dict[tuple[int, int], list[str]] = {}
    for s in strings.values():
        by_pair.setdefault(tuple(sorted((s["a"], s["b"]))), []).append(s["name"])
    for _pair, here in sorted(by_pair.items()):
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
                return True
    return False


def _canonical_model(model: Model, strings, protected, pos, taut, inputs, grounded,
                     name, extras) -> tuple[Model, list]:
    """Step 4: the model of the kept nodes (junctions at their mean taut
    equilibrium) and merged strings, in the order of their first member;
    returns it and the kept strings in that order."""
    names = model.node_names
    used = {s["a"] for s in strings.values()} | {s["b"] for s in strings.values()}
    node_taut = np.zeros((taut.shape[0], model.n_user_nodes), bool)
    for k, e in enumerate(model.elements):
        node_taut[:, e.nodes[0]] |= taut[:, k]
        node_taut[:, e.nodes[1]] |= taut[:, k]
    b = ModelBuilder(name or f"{model.name} (canonical)")
    for i in range(model.n_user_nodes):
        if i not in used and i not in protected:
            continue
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
    return b.finalize(), order


def _report(model: Model, canon: Model, tests, inputs, grounded, removed, merged, notes,
            order, protected) -> dict:
    """What the reduction did (see `reduce_network`), without the check."""
    names = model.node_names
    used = {s["a"] for s in order} | {s["b"] for s in order}
    series_nodes = {m["node"] for m in merged if m["kind"] == "series"}
    removed_nodes = [{"node": n, "why": ("inside a series chain" if n in series_nodes
                                         else "no string left")}
                     for i, n in enumerate(names) if i not in used and i not in protected]
    return {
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
    res, ten, pos, taut = _equilibria(model, inputs, tests)
    strings, removed = _drop_slack(model, ten, taut)
    protected = {model.node_index(n) for n in set(inputs) | set(grounded)}
    allowed = _allowed_imbalance(model, res, ten, removed)
    merged, notes, refused = [], [], set()     # refused: series nodes (reported once)
    while (_merge_one_series(strings, protected, refused, pos, allowed, model.node_names,
                             merged, notes)
           or _merge_one_parallel(strings, merged)):
        pass
    canon, order = _canonical_model(model, strings, protected, pos, taut, inputs, grounded,
                                    name, extras)
    report = _report(model, canon, tests, inputs, grounded, removed, merged, notes, order,
                     protected)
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
    res = res if res is not None else solve_tests(model, inputs, tests)
    cres = solve_tests(canon, inputs, tests)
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
    file as ``test_kind``; ``n_tests``, ``seed``: see
    `ti_tendon.inference.streams.canonical_tests`.  Returns ``(canonical Model,
    report)`` (see `reduce_network`); raises `StudyError` / `ModelError` on bad
    input, before any solve."""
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
    from ..model_file import model_to_toml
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

"""Form-finding: rest lengths that make the drawn network an equilibrium under
the muscle tone, and the batched settling that follows.

Rest lengths (`Variant.rest`):

* ``draped`` — each string's draped length in the posture being built: the
  network is drawn just taut on the bones of that posture (the straight line
  between its end nodes, each particle pushed radially out of the bones exactly
  as the solver's start does), so the equilibrium comes from the loads alone.
* ``tone`` — form-finding (`form_find`): the paper's networks always carry "at
  least a 10-N tension at each input tendon simulating muscle tone"; we choose
  rest lengths so that the drawn network *is* the equilibrium under that tone.
  Unknowns: one tension T ≥ 0 per string (a frictionless wrap carries one
  tension, so each string pulls its end nodes along its first and last segment
  with the same T), a contact force ≥ 0 along the outward normal at every free
  user node that lies on a bone, and a free reaction along the plane normal at
  C1 and C2.  Equations: force balance of every free user node under the tone
  (particles are not balanced individually: they slide along the bone; but
  relaxing them shortens the drawn chords over the bones by 0.1–0.5 mm, as
  much as the tone stretches a string, 10 N / 785 N ≈ 1.3 % — one more reason
  for the settling step below).  We solve the bounded least squares problem
  ``min |A x + b|² + μ |T|²`` (SciPy's ``lsq_linear``, BVLS, μ = 1e-9, a
  weight on Σ T² against the squared residual): where balance is possible it
  is met to ~1e-8 N, and among the tensions that balance the tone (a set with
  more than one member only where the unknowns outnumber the equations, here
  with the C1 → I band in flexion) it picks the least-norm one (smallest
  Σ T²).  The
  largest unbalanced force left is reported (`form_find`'s ``residual``).  Then
  L0 = L / (1 + T / EA) per string, L its drawn path length, EA = E·π r².
  The schematic drawing is *not* an equilibrium under the tone for any T ≥ 0:
  counted per symmetric half, the free junctions give as many balance
  equations as there are tensions and contact forces, and the exact solution
  needs negative tensions, so 0.03–4 N stay unbalanced (only the C1 → I band
  in flexion adds enough unknowns).  So the form-finding ends with one batched
  relaxation under the tone alone (`form_found`): the junctions settle by
  0.4–10 mm (``extras["_form"]["settle_move"]``), and that settled network,
  with the rest lengths above, is the variant's drawn network — an exact
  equilibrium under the tone, and the start of every loaded case.
* ``tone_shared`` — as ``tone``, but the tone shared by every string that can
  carry it (issue 23; fixed before any result was looked at): the same
  unknowns, bounds and balance equations, and the same balance — any x with
  A x = A x_ln, x_ln the least-norm solution above (the balance the bounded
  least squares reaches is unique in A x, so these are exactly the tensions
  that balance the tone as well as it can be balanced) — but the tensions
  chosen by two linear programmes (SciPy's ``linprog``, HiGHS):
  (1) maximise t, the smallest string tension, T_k ≥ t for every string,
  with t ≤ the smallest tone input (10 N: a string need not share more than
  the tone; without the cap a self-stress of the strings against the bones
  could make t unbounded), giving t*; (2) among those with every T_k ≥ t*,
  the least total tension Σ T_k.  x_ln is feasible in both, so the smallest
  tension is never below the least-norm one's; where the equations fix the
  tensions (unknowns not outnumbering equations) both rules agree.  Rest
  lengths and the settling are as for ``tone``.
* ``reference`` — tendons do not change length with posture: the ``tone``
  rest lengths of the extended posture (same layout, band and insertion) are
  kept in every posture; in flexion the network then finds its own
  equilibrium away from its drawing.
"""
from __future__ import annotations

import math

import numpy as np

from ..model import STRING, Model
from ..physics import capsule_surface_point
from .anatomy import TONE, Geometry
from .network import drape, loads_for, path_lengths, remodel

FORM_REGULARISATION = 1e-9   # μ of form_find's least-norm choice
SETTLE_MAX_ITER = 10_000     # sweeps; settling needs < 5,000 where it converges
FORM_RULES = ("least_norm", "shared")   # form_find's choice: rest rules tone, tone_shared


def bone_gap(model: Model, p: np.ndarray, positions: np.ndarray):
    """(gap mm, outward unit normal) of point ``p`` to the nearest bone surface,
    bones placed by ``positions`` (N, 3)."""
    best, normal = np.inf, np.zeros(3)
    for c, (ia, ib) in enumerate(model.bone_nodes):
        _, n, dist = capsule_surface_point(p, positions[ia], positions[ib],
                                           model.bone_radius[c])
        gap = float(dist) - model.bone_radius[c]
        if gap < best:
            best, normal = gap, n
    return best, normal


def _balance_columns(model: Model, x: np.ndarray, contact_gap: float):
    """The unknowns of the tone's balance at the drawing ``x`` (N, 3): their
    columns of the free user nodes' force balance (3 rows per node), what each
    is (``("tension", element)``, ``("contact", node)``, ``("plane", node)``) and
    its bounds.  Returns ``(A, cols, lower, upper, free)``."""
    free = [i for i in range(model.n_user_nodes) if not model.fixed[i]]
    row = {i: 3 * k for k, i in enumerate(free)}
    blocks, cols, lower, upper = [], [], [], []

    def add(col, what, lo):
        blocks.append(col)
        cols.append(what)
        lower.append(lo)
        upper.append(np.inf)

    for k, e in enumerate(model.elements):
        if e.kind != STRING:
            continue
        col = np.zeros(3 * len(free))
        p = model.paths[k]
        for end, nxt in ((p[0], p[1]), (p[-1], p[-2])):
            if end in row:
                u = x[nxt] - x[end]
                col[row[end]: row[end] + 3] += u / np.linalg.norm(u)
        add(col, ("tension", k), 0.0)
    for i in free:
        if model.contact[i]:
            gap, normal = bone_gap(model, x[i], x)
            if gap <= contact_gap:
                col = np.zeros(3 * len(free))
                col[row[i]: row[i] + 3] = normal
                add(col, ("contact", i), 0.0)
        nrm = model.plane_normal[i]
        if np.any(nrm != 0):
            col = np.zeros(3 * len(free))
            col[row[i]: row[i] + 3] = nrm
            add(col, ("plane", i), -np.inf)
    return np.stack(blocks, axis=1), cols, lower, upper, free


def _shared_tone(A: np.ndarray, v_ln: np.ndarray, lower, upper, n_strings: int,
                 cap: float) -> np.ndarray:
    """The ``tone_shared`` rule (module docstring): among x within the bounds
    with A x = A v_ln, maximise the smallest of the first ``n_strings`` entries
    (capped at ``cap``), then minimise their sum.  Falls back to ``v_ln`` where
    a programme fails."""
    from scipy.optimize import linprog

    n = A.shape[1]
    target = A @ v_ln
    scale = max(1.0, float(np.abs(A).max()))
    bounds = [(lo, None if hi == np.inf else hi) if lo != -np.inf else (None, None)
              for lo, hi in zip(lower, upper)]
    # (1) variables [x, t]: maximise t, x_k - t >= 0 for the strings
    A_eq = np.hstack([A, np.zeros((A.shape[0], 1))]) / scale
    G = np.zeros((n_strings, n + 1))
    G[np.arange(n_strings), np.arange(n_strings)] = -1.0
    G[:, n] = 1.0
    c = np.zeros(n + 1)
    c[n] = -1.0
    r1 = linprog(c, A_ub=G, b_ub=np.zeros(n_strings), A_eq=A_eq, b_eq=target / scale,
                 bounds=bounds + [(None, cap)], method="highs")
    if r1.status != 0:
        return v_ln
    t_star = max(float(r1.x[n]) - 1e-9, float(v_ln[:n_strings].min()))
    # (2) least total tension with every string at >= t*
    c2 = np.zeros(n)
    c2[:n_strings] = 1.0
    b2 = [(max(lo, t_star), hi) if k < n_strings else (lo, hi)
          for k, (lo, hi) in enumerate(bounds)]
    r2 = linprog(c2, A_eq=A / scale, b_eq=target / scale, bounds=b2, method="highs")
    return r2.x if r2.status == 0 else r1.x[:n]


def form_find(model: Model, tone=TONE, positions: np.ndarray | None = None,
              contact_gap: float = 0.2, rule: str = "least_norm") -> dict:
    """Tensions that make the drawn network an equilibrium under ``tone``
    (EE, DI, PI newtons), as described in the module docstring.

    ``positions`` (N, 3) default to `drape`; a free user node within
    ``contact_gap`` mm of a bone may be pushed by it.  Returns
    ``{"tension": (n_elements,) N (0 for non-strings), "contact": {node: N},
    "plane": {node: N}, "residual": N, "rest_length": (n_elements,) mm}`` where
    ``residual`` is the largest unbalanced force left on a free user node and
    ``rest_length`` = L / (1 + T / EA) for strings (the model's own otherwise).
    ``rule`` 'least_norm' (rest rule ``tone``) or 'shared' (``tone_shared``)
    picks among tensions that balance the tone equally well."""
    if rule not in FORM_RULES:
        raise ValueError(f"rule must be one of {', '.join(FORM_RULES)}, got {rule!r}")
    from scipy.optimize import lsq_linear

    x = drape(model) if positions is None else np.asarray(positions, float)
    A, cols, lower, upper, free = _balance_columns(model, x, contact_gap)
    strings = [k for kind, k in cols if kind == "tension"]     # the first columns
    loads = loads_for(model, tuple(float(t) for t in tone))
    b = np.concatenate([loads[i] for i in free])
    reg = np.zeros((len(strings), len(cols)))
    reg[np.arange(len(strings)), np.arange(len(strings))] = math.sqrt(FORM_REGULARISATION)
    sol = lsq_linear(np.vstack([A, reg]), np.concatenate([-b, np.zeros(len(strings))]),
                     bounds=(lower, upper), method="bvls", tol=1e-14, max_iter=10_000)
    v = sol.x
    if rule == "shared":
        v = _shared_tone(A, v, lower, upper, len(strings), float(min(tone)))
    unbalanced = (A @ v + b).reshape(-1, 3)
    tension = np.zeros(model.n_elements)
    out = {"contact": {}, "plane": {}}
    for (kind, j), val in zip(cols, v):
        if kind == "tension":
            tension[j] = val
        else:
            out[kind][model.node_names[j]] = float(val)
    lengths = path_lengths(model, x)
    rest = model.named_rest_lengths().copy()
    for k in strings:
        e = model.elements[k]
        rest[k] = lengths[k] / (1.0 + tension[k] / (e.modulus * e.area))
    out.update(tension=tension, residual=float(np.linalg.norm(unbalanced, axis=1).max()),
               rest_length=rest)
    return out


def _tone_loads(model: Model, g: Geometry) -> np.ndarray:
    full = np.zeros((model.n_nodes, 3))
    full[: model.n_user_nodes] = loads_for(model, TONE, g)
    return full


def finger_step_caps(models: list) -> np.ndarray:
    """(len(models), N) mm: the relaxation step caps of each network — those of
    the first network in ``models`` with the same bone radii (the same finger):
    what each network had when every finger was solved in a call of its own
    (a call takes its step caps from its first model,
    `solvers.relaxation.default_step_cap`)."""
    from ..solvers.relaxation import default_step_cap, default_string_model

    exact = default_string_model() == "exact"
    first: dict = {}
    out = []
    for m in models:
        key = tuple(m.bone_radius)
        if key not in first:
            first[key] = default_step_cap(m, m.bone_radius[None], exact)
        out.append(first[key])
    return np.stack(out)


def network_key(model: Model, *arrays) -> bytes:
    """The bytes of a network's inputs to a solve — its structure (element ends),
    start positions and ``arrays`` (its rest lengths, loads, bone radii, step
    caps ...): equal keys, equal answers (a network's answer depends on its own
    inputs only)."""
    return b"".join(np.ascontiguousarray(a).tobytes()
                    for a in (model.ends, model.positions) + arrays)


def solve_networks(models: list, *, rest_length=None, loads=None, step_cap=None,
                   max_iter: int):
    """One batched `ti_tendon.solve` of networks of one structure (the same nodes
    and elements), of any fingers: each network starts from its model's
    positions (which also place its fixed nodes), with its model's rest lengths,
    loads and bone radii (``rest_length`` (B, n_elements) mm and ``loads``
    (B, N, 3) N replace them) and its finger's step caps (`finger_step_caps`, or
    ``step_cap`` (B, N) mm), so each answer is the one its finger gives solved
    alone.  Networks whose inputs are equal bit for bit (`network_key`: e.g. a
    variant's extended cases that another variant shares) are solved once.
    Returns the `Result`, network b being ``models[b]``."""
    from ..solver import solve
    pos = np.stack([m.positions for m in models])
    rest = (np.stack([m.named_rest_lengths() for m in models]) if rest_length is None
            else np.asarray(rest_length, float))
    load = np.stack([m.loads for m in models]) if loads is None else np.asarray(loads, float)
    radii = np.stack([m.bone_radius for m in models])
    caps = finger_step_caps(models) if step_cap is None else np.asarray(step_cap, float)
    first: dict = {}
    inverse = np.array([first.setdefault(network_key(m, rest[b], load[b], radii[b], caps[b]),
                                         len(first)) for b, m in enumerate(models)])
    unique = np.unique(inverse, return_index=True)[1]     # first of each, in id order
    r = solve(models[0], positions=pos[unique], rest_length=rest[unique],
              loads=load[unique], bone_radius=radii[unique], step_cap=caps[unique],
              max_iter=max_iter)
    return r if len(unique) == len(models) else r.take(inverse)


def form_found(drafts: list, geoms: list, rule: str = "least_norm", memo=None) -> list:
    """Form-find a list of drafts of one structure (any fingers): `form_find` at
    each drawing, then one batched relaxation under the tone (`solve_networks`;
    the drawing is in general not exactly balanced; the settled network is the
    variant's drawn network).  ``memo``: a dict shared by several calls (e.g. by
    the variants of one study) — a settling whose inputs another call already
    solved bit for bit (`network_key`) is taken from it, not solved again."""
    forms = [form_find(d, rule=rule) for d in drafts]
    rest = np.stack([f["rest_length"] for f in forms])
    tone = np.stack([_tone_loads(d, g) for d, g in zip(drafts, geoms)])
    caps = finger_step_caps(drafts)
    memo = {} if memo is None else memo
    keys = [network_key(d, rest[b], tone[b], d.bone_radius, caps[b], SETTLE_MAX_ITER)
            for b, d in enumerate(drafts)]
    todo = [b for b, k in enumerate(keys) if k not in memo]
    if todo:
        r = solve_networks([drafts[b] for b in todo], rest_length=rest[todo], loads=tone[todo],
                           step_cap=caps[todo], max_iter=SETTLE_MAX_ITER)
        for j, b in enumerate(todo):
            memo.setdefault(keys[b], (r.positions[j], bool(r.converged[j]),
                                      int(r.iterations[j]), r.tension[j].copy()))
    out = []
    nu = drafts[0].n_user_nodes
    for b, (d, f) in enumerate(zip(drafts, forms)):
        positions, settled, sweeps, tone_tension = memo[keys[b]]
        moved = np.linalg.norm(positions[:nu] - d.positions[:nu], axis=1)
        moved[d.fixed[:nu]] = 0.0
        form = {"tension": f["tension"], "residual": f["residual"],
                "settled": settled, "settle_sweeps": sweeps,
                "settle_move": float(moved.max()),
                "settle_move_node": d.node_names[int(np.argmax(moved))],
                "tone_tension": tone_tension.copy()}
        out.append(remodel(d, rest=rest[b], positions=positions, extras={"_form": form}))
    return out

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


def form_find(model: Model, tone=TONE, positions: np.ndarray | None = None,
              contact_gap: float = 0.2) -> dict:
    """Tensions that make the drawn network an equilibrium under ``tone``
    (EE, DI, PI newtons), as described in the module docstring.

    ``positions`` (N, 3) default to `drape`; a free user node within
    ``contact_gap`` mm of a bone may be pushed by it.  Returns
    ``{"tension": (n_elements,) N (0 for non-strings), "contact": {node: N},
    "plane": {node: N}, "residual": N, "rest_length": (n_elements,) mm}`` where
    ``residual`` is the largest unbalanced force left on a free user node and
    ``rest_length`` = L / (1 + T / EA) for strings (the model's own otherwise)."""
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


def same_bones(models: list) -> list:
    """Indices of ``models`` grouped by their bone radii: a batched solve takes
    the bones' capsules from its first model (radii are not a batched override),
    so only networks with equal radii may share a batch."""
    groups: dict = {}
    for i, m in enumerate(models):
        groups.setdefault(tuple(np.round(m.bone_radius, 12)), []).append(i)
    return list(groups.values())


def form_found(drafts: list, geoms: list) -> list:
    """Form-find a list of drafts of one structure: `form_find` at each drawing,
    then a batched relaxation under the tone, one batch per set of bone radii
    (the drawing is in general not exactly balanced; the settled network is the
    variant's drawn network)."""
    from ..solver import solve
    forms = [form_find(d) for d in drafts]
    rest = np.stack([f["rest_length"] for f in forms])
    tone = np.stack([_tone_loads(d, g) for d, g in zip(drafts, geoms)])
    settled = [None] * len(drafts)
    for idx in same_bones(drafts):
        r = solve(drafts[idx[0]], positions=np.stack([drafts[i].positions for i in idx]),
                  rest_length=rest[idx], loads=tone[idx], max_iter=SETTLE_MAX_ITER)
        for j, i in enumerate(idx):
            settled[i] = (r, j)
    out = []
    nu = drafts[0].n_user_nodes
    for i, (d, f) in enumerate(zip(drafts, forms)):
        r, b = settled[i]
        moved = np.linalg.norm(r.positions[b, :nu] - d.positions[:nu], axis=1)
        moved[d.fixed[:nu]] = 0.0
        form = {"tension": f["tension"], "residual": f["residual"],
                "settled": bool(r.converged[b]), "settle_sweeps": int(r.iterations[b]),
                "settle_move": float(moved.max()),
                "settle_move_node": d.node_names[int(np.argmax(moved))],
                "tone_tension": r.tension[b].copy()}
        out.append(remodel(d, rest=rest[i], positions=r.positions[b], extras={"_form": form}))
    return out

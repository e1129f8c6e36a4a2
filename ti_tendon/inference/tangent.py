"""The equilibrium's tangent: linear response of a lattice at an equilibrium.

* `tangent_stiffness` — the in-plane tangent stiffness of the taut links.
* `tangent_response` — a model's response to other tests, one linear step
  from its equilibrium under the nearest test (screening of candidate tests,
  `ti_tendon.inference.eea.choose_test`).
* `rest_length_jacobian` — d(reactions, input locations)/d(rest lengths) at
  an equilibrium (Levenberg–Marquardt refinement, `ti_tendon.inference.refine`).

Exact to first order while no link changes between slack and taut.  Only the
in-plane (x, y) degrees of freedom: the lattices are planar and every load is
in the plane.
"""
from __future__ import annotations

import numpy as np

from .lattice import Lattice


def nearest(reference, query) -> np.ndarray:
    """Index into ``reference`` (R, n, 3) of the nearest test to each query (Q, n, 3)."""
    r = np.asarray(reference, float).reshape(len(reference), -1)
    q = np.asarray(query, float).reshape(len(query), -1)
    d = ((q[:, None] - r[None]) ** 2).sum(axis=2)
    return d.argmin(axis=1)


def tangent_stiffness(lattice: Lattice, rest, positions) -> np.ndarray:
    """In-plane tangent stiffness (U, 2N, 2N) of genome ``rest`` (L,) at
    positions (U, N, 3): taut links contribute ``EA/L0 n nᵀ + T/L (I − n nᵀ)``
    (DOF 2·node + axis)."""
    m = lattice.model
    rest = np.asarray(rest, float)
    x = np.asarray(positions, float)[..., :2]
    U, N = x.shape[0], x.shape[1]
    ends, EA = m.ends, m.stiffness
    d = x[:, ends[:, 1]] - x[:, ends[:, 0]]                       # (U, E, 2)
    L = np.linalg.norm(d, axis=2)
    n = d / np.maximum(L, 1e-300)[..., None]
    taut = L > rest
    k_ax = np.where(taut, EA / rest, 0.0)
    kg = np.where(taut, EA * (L - rest) / rest / np.maximum(L, 1e-300), 0.0)
    nn = n[..., :, None] * n[..., None, :]
    ke = k_ax[..., None, None] * nn + kg[..., None, None] * (np.eye(2) - nn)   # (U, E, 2, 2)
    i, j = ends[:, 0], ends[:, 1]
    r = np.arange(2)
    rows = lambda a: (2 * a[:, None, None] + r[None, :, None])
    cols = lambda b: (2 * b[:, None, None] + r[None, None, :])
    flat = np.concatenate([(rows(a) * 2 * N + cols(b)).reshape(len(ends), 4)
                           for a, b in ((i, i), (j, j), (i, j), (j, i))], axis=1)   # (E, 16)
    w = np.concatenate([ke.reshape(U, -1, 4)] * 2 + [-ke.reshape(U, -1, 4)] * 2, axis=2)
    off = (np.arange(U) * (2 * N) ** 2)[:, None, None]
    K = np.bincount((flat[None] + off).ravel(), weights=w.ravel(), minlength=U * (2 * N) ** 2)
    return K.reshape(U, 2 * N, 2 * N)


def tangent_response(lattice: Lattice, rest, positions, reactions, tests, queries, near):
    """Linear prediction of a model's response to query tests.

    The model (genome ``rest`` (L,)) is in equilibrium at ``positions`` (T, N, 3)
    with ``reactions`` (T, G, 3) under ``tests`` (T, n_inputs, 3).  Query c
    (C, n_inputs, 3) is predicted from its anchor ``near[c]`` by the tangent
    stiffness there (`tangent_stiffness`, in-plane): δx = K_ff⁺ δf, δR = K_gf δx
    (K_ff⁺: pseudo-inverse, so mechanisms do not move).  Exact to first order
    while no link changes between slack and taut.  Returns (reactions (C, G,
    3), positions (C, N, 3))."""
    m = lattice.model
    pos = np.asarray(positions, float)
    free = np.nonzero(~m.fixed)[0]
    grounded = lattice.grounded_index
    fdof = (2 * free[:, None] + np.arange(2)).ravel()
    gdof = (2 * grounded[:, None] + np.arange(2)).ravel()
    slot = {nd: k for k, nd in enumerate(free)}
    in_slot = np.array([slot[nd] for nd in lattice.input_index])
    queries = np.asarray(queries, float)
    tests = np.asarray(tests, float)
    near = np.asarray(near, int)
    C = queries.shape[0]
    used, inv = np.unique(near, return_inverse=True)
    K = tangent_stiffness(lattice, rest, pos[used])
    Kff = K[:, fdof][:, :, fdof]
    Kgf = K[:, gdof][:, :, fdof]
    Ainv = np.linalg.pinv(Kff, rcond=1e-10, hermitian=True)       # (U, F, F)
    df = np.zeros((C, len(free), 2))
    df[:, in_slot] = queries[:, :, :2] - tests[near][:, :, :2]
    df = df.reshape(C, -1)
    dx = np.einsum("cij,cj->ci", Ainv[inv], df)
    dr = np.einsum("cij,cj->ci", Kgf[inv], dx)
    xs = pos[near].copy()
    xs[:, free, :2] += dx.reshape(C, -1, 2)
    rs = np.asarray(reactions, float)[near].copy()
    rs[:, :, :2] += dr.reshape(C, -1, 2)
    return rs, xs


def rest_length_jacobian(lattice: Lattice, rest, positions):
    """d(reactions)/d(rest lengths) and d(input locations)/d(rest lengths) of
    genome ``rest`` (L,) at its equilibria ``positions`` (U, N, 3).

    A taut link e (nodes i → j, unit vector n, length ℓ) has tension
    T = EA (ℓ − r_e) / r_e, so ∂T/∂r_e = −EA ℓ / r_e² and its force on node i
    (T n) and on node j (−T n) change by ∓EA ℓ / r_e² n per unit rest length:
    G = ∂g/∂r (2N, L), g the links' forces on the nodes.  Equilibrium
    g_f + f_ext = 0 with K = −∂g/∂x gives dx_f = K_ff⁺ G_f dr, and the reactions
    R = −g_g change by dR = K_gf dx_f − G_g dr (K_ff⁺: pseudo-inverse, so
    mechanisms do not move).  Slack links have zero columns.

    Returns (dR (U, G, 3, L), dX (U, n_inputs, 3, L)); the z rows are zero."""
    m = lattice.model
    rest = np.asarray(rest, float)
    pos = np.asarray(positions, float)
    x = pos[..., :2]
    U, N = x.shape[0], x.shape[1]
    L = len(rest)
    ends, EA = m.ends, m.stiffness
    d = x[:, ends[:, 1]] - x[:, ends[:, 0]]                       # (U, E, 2)
    ell = np.linalg.norm(d, axis=2)
    n = d / np.maximum(ell, 1e-300)[..., None]
    taut = ell > rest
    dT = np.where(taut, -EA * ell / rest ** 2, 0.0)               # (U, E)
    Gm = np.zeros((U, L, N, 2))                                   # (pairs e, node unique)
    e = np.arange(L)
    Gm[:, e, ends[:, 0]] = dT[..., None] * n
    Gm[:, e, ends[:, 1]] = -dT[..., None] * n
    Gm = np.moveaxis(Gm, 1, 3)                                    # (U, N, 2, L)
    Gm = Gm.reshape(U, 2 * N, L)
    free = np.nonzero(~m.fixed)[0]
    grounded = lattice.grounded_index
    fdof = (2 * free[:, None] + np.arange(2)).ravel()
    gdof = (2 * grounded[:, None] + np.arange(2)).ravel()
    K = tangent_stiffness(lattice, rest, pos)
    Kff = K[:, fdof][:, :, fdof]
    Kgf = K[:, gdof][:, :, fdof]
    Ainv = np.linalg.pinv(Kff, rcond=1e-10, hermitian=True)
    dxf = Ainv @ Gm[:, fdof]                                      # (U, F, L)
    dRg = Kgf @ dxf - Gm[:, gdof]                                 # (U, 2G, L)
    slot = {nd: k for k, nd in enumerate(free)}
    in_slot = np.array([slot[nd] for nd in lattice.input_index])
    dR = np.zeros((U, len(grounded), 3, L))
    dR[:, :, :2] = dRg.reshape(U, len(grounded), 2, L)
    dX = np.zeros((U, len(in_slot), 3, L))
    dX[:, :, :2] = dxf.reshape(U, len(free), 2, L)[:, in_slot]
    return dR, dX

"""An independent oracle for exact strings: shortest paths over capsules and
network equilibria by constrained minimum potential energy (NumPy/SciPy).

A string's path is a fine polyline ``a = p_0, p_1 … p_n, p_{n+1} = b`` (N =
n + 1 pieces) whose *pieces* are kept outside every capsule (segment-to-axis
distance ≥ radius, so the polyline is circumscribed about the curved parts and
a straight piece leaving a bone is tangent to it).  Its length is the energy
length ``L̃ = √(N Σ |p_{i+1} − p_i|²)`` (≥ the polyline's length, equal when
the pieces are equal): minimising L̃ gives the discrete geodesic with evenly
spaced points — strictly convex in the spacing, so points neither slide
freely along straight pieces nor migrate — and L̃ converges to the exact
length as h².  Each refinement inserts the midpoint of every piece (h halves
exactly; halves of clear pieces are clear) and the last two levels are
extrapolated in h² (Richardson).  What is left is a grid-phase error where a
path touches down or lifts off (which piece holds the tangent point), ~h³,
so accuracy comes from refinement as much as from extrapolation.

One primal–dual interior-point method does every minimisation: a log barrier
on every piece–capsule and contact-node–capsule gap, sparse Newton steps
(the Hessian of the Lagrangian, with the pieces' gap curvature by central
differences of the analytic gradient, or without it when that step fails),
Levenberg damping, a per-point trust region, Armijo backtracking on the
barrier function; each string's axial stiffness k ∇L̃ ∇L̃ᵀ enters by Woodbury,
the Newton matrix staying sparse.  `shortest_path` minimises one polyline's
L̃; `solve_network` minimises Π = Σ W(L̃) − Σ F·x over the free nodes *and*
every string's polyline points at once: a string has one length and one
tension T = W′(L̃), and its force on an end node is T along its end piece.

It shares no code with the kernels or with `ti_tendon.physics.wrapped_segment`
(which it checks); from `ti_tendon.physics` it takes the element law only.
Units: mm, N, N·mm for energies.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .model import BONE, STRING, Model
from .physics import element_energy, element_tension_and_stiffness

__all__ = ["shortest_path", "solve_network", "segment_capsule_gap", "outside_capsules"]

_TAU = 0.995          # fraction-to-boundary rule of the interior point steps
_KAPPA = 1e10         # how far a multiplier may leave μ / gap (centrality)
_MU_MIN = 1e-13       # final barrier parameter, relative to the force scale (N·mm / N)


# --------------------------------------------------------------------- geometry
def _dot(u, v):
    return np.einsum("ij,ij->i", u, v)


def _closest_params(p, q, a, b):
    """Parameters (s, t) ∈ [0, 1]² of the closest points of segments p→q and a→b
    (arrays (K, 3)); a zero-length segment is a point.  Parallel segments take
    s = 0 (any closest pair gives the same distance)."""
    d1, d2, r = q - p, b - a, p - a
    A, E, F = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    B, C = _dot(d1, d2), _dot(d1, r)
    As, Es = np.where(A > 0, A, 1.0), np.where(E > 0, E, 1.0)
    denom = A * E - B * B
    general = denom > 1e-14 * A * E
    s = np.where(general, np.clip((B * F - C * E) / np.where(general, denom, 1.0), 0, 1), 0.0)
    t = (B * s + F) / Es
    outside = (t < 0) | (t > 1)
    t = np.clip(t, 0, 1)
    s = np.where(outside, np.clip((B * t - C) / As, 0, 1), s)
    # a point against a segment, either way round
    s = np.where(E == 0, np.clip(-C / As, 0, 1), s)
    t = np.where(E == 0, 0.0, t)
    t = np.where(A == 0, np.clip(F / Es, 0, 1), t)
    s = np.where(A == 0, 0.0, s)
    return s, t


def segment_capsule_gap(p, q, a, b, radius):
    """Distance (mm) from segment p→q to the capsule around a→b minus its radius,
    the outward unit normal n (from the axis to the segment), and the closest
    parameters (s on p→q, t on a→b): ∂gap/∂p = (1−s) n, ∂/∂q = s n,
    ∂/∂a = −(1−t) n, ∂/∂b = −t n.  All arrays (K, 3) / (K,)."""
    p, q, a, b = (np.atleast_2d(np.asarray(v, float)) for v in (p, q, a, b))
    s, t = _closest_params(p, q, a, b)
    diff = (p + s[:, None] * (q - p)) - (a + t[:, None] * (b - a))
    dist = np.linalg.norm(diff, axis=1)
    n = diff / np.maximum(dist, 1e-300)[:, None]
    return dist - np.asarray(radius, float), n, s, t


def _point_gap(x, cap):
    """Gap (mm) and outward normal of points x (K, 3) against one capsule."""
    a, b, r = cap
    k = len(x)
    g, n, _, _ = segment_capsule_gap(x, x, np.broadcast_to(a, (k, 3)), np.broadcast_to(b, (k, 3)),
                                     np.full(k, r))
    return g, n


def _perpendicular(v):
    """A unit vector perpendicular to v."""
    v = v / max(np.linalg.norm(v), 1e-300)
    w = np.eye(3)[int(np.argmin(np.abs(v)))]
    w = w - (w @ v) * v
    return w / np.linalg.norm(w)


def _push_out(points, movable, caps, margin=0.05, dome=True):
    """Move the movable polyline points out of every capsule (to ``(1 + margin) r``).

    ``dome``: the points of one capsule crossing all move along one direction
    (away from the axis at the crossing's deepest point), so a chord through a
    bone becomes a detour round one side of it; otherwise (a draped start) each
    point moves radially.  Later passes are radial (points already lie near the
    surfaces, their normals consistent)."""
    x = np.array(points, float)
    for sweep in range(12):
        moved = False
        for (a, b, r) in caps:
            a, b = np.asarray(a, float), np.asarray(b, float)
            g, n = _point_gap(x, (a, b, r))
            inside = movable & (g < margin * r * (1 - 1e-9))
            if not inside.any():
                continue
            moved = True
            if dome and sweep == 0:
                # one direction for the whole crossing: from the axis to the
                # chord's closest approach (any normal if it passes through)
                gc, nc, _, _ = segment_capsule_gap(x[0], x[-1], a, b, r)
                u = nc[0]
                if gc[0] + r < 1e-6 * r:
                    chord, axis = x[-1] - x[0], b - a
                    c = np.cross(axis, chord) if np.linalg.norm(axis) > 0 else np.zeros(3)
                    u = c / np.linalg.norm(c) if np.linalg.norm(c) > 1e-12 else _perpendicular(chord)
                for i in np.nonzero(inside)[0]:
                    lo, hi = 0.0, 4.0 * r + abs(g[i])
                    for _ in range(60):   # bisection on the lift along u
                        mid = 0.5 * (lo + hi)
                        if _point_gap(x[i:i + 1] + mid * u, (a, b, r))[0][0] < margin * r:
                            lo = mid
                        else:
                            hi = mid
                    x[i] = x[i] + hi * u
            else:
                x[inside] += ((margin * r - g[inside]) * (1 + 1e-9))[:, None] * n[inside]
        if not moved:
            break
    return x


def outside_capsules(points, capsules):
    """Smallest gap (mm) of points (K, 3) against capsules ``(p0, p1, radius)``:
    negative where a point lies inside one."""
    x = np.atleast_2d(np.asarray(points, float))
    gaps = [_point_gap(x, (np.asarray(a, float), np.asarray(b, float), float(r)))[0]
            for a, b, r in capsules]
    return np.min(gaps, axis=0) if gaps else np.full(len(x), np.inf)


# ------------------------------------------------------------ the interior point
class _Problem:
    """min Π(X) over the free coordinates z (X = X0 + M z, M sparse) subject to
    gap(point, capsule) > 0 for the listed pairs, by a primal–dual interior
    point method.

    ``chains``: polylines (index arrays into X, first to last point), each an
    element with the law ``laws`` (arrays per chain: rest, ea, string,
    toe_strain, toe_shape; eps a vanishing virtual tension that keeps slack
    strings' polylines geodesics) or, with ``length_only``, W = L̃.  ``caps``:
    (index of p0, index of p1, radius) into X.  ``scale``: the force scale (N)."""

    def __init__(self, X0, M, chains, laws, caps, pairs, loads, scale, length_only=False):
        self.X0, self.M = np.asarray(X0, float), M.tocsr()
        self.MT = self.M.T.tocsr()
        self.nz = M.shape[1]
        self.loads = np.zeros_like(self.X0) if loads is None else np.asarray(loads, float)
        self.scale, self.length_only, self.laws = float(scale), length_only, laws
        self.n_chain = len(chains)
        self.seg_p = np.concatenate([c[:-1] for c in chains]).astype(int)
        self.seg_q = np.concatenate([c[1:] for c in chains]).astype(int)
        self.seg_chain = np.concatenate([np.full(len(c) - 1, k) for k, c in enumerate(chains)])
        self.pieces = np.array([len(c) - 1 for c in chains], float)
        # constraints (p, q, capsule, radius): a piece p→q, or a point (p == q)
        self.cp = np.array([c[0] for c in pairs], int)
        self.cq = np.array([c[1] for c in pairs], int)
        self.cc = np.array([c[2] for c in pairs], int)
        self.c0 = np.array([caps[c[2]][0] for c in pairs], int)
        self.c1 = np.array([caps[c[2]][1] for c in pairs], int)
        self.cr = np.array([c[3] for c in pairs], float)
        self.ncon = len(pairs)
        self.point = self.cp == self.cq
        ell0 = np.linalg.norm(self.X0[self.seg_q] - self.X0[self.seg_p], axis=1)
        radii = [c[2] for c in caps]
        self.step_cap = 0.25 * min(min(radii, default=np.inf),
                                   float(np.median(ell0)) * 4 if ell0.size else np.inf)
        if not np.isfinite(self.step_cap):
            self.step_cap = np.inf

    def positions(self, z):
        return self.X0 + (self.M @ z).reshape(-1, 3)

    def gaps(self, X):
        if self.ncon == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        return segment_capsule_gap(X[self.cp], X[self.cq], X[self.c0], X[self.c1], self.cr)

    def jacobian_X(self, n, s, t):
        """∂gap/∂X (ncon, 3 N_X): (1 − s) n and s n at the piece's ends,
        −(1 − t) n and −t n at the capsule's (the lever rule)."""
        rows = np.repeat(np.arange(self.ncon), 12)
        pts = np.stack([self.cp, self.cq, self.c0, self.c1], axis=1)
        w = np.stack([1 - s, s, -(1 - t), -t], axis=1)
        cols = (pts[:, :, None] * 3 + np.arange(3)).reshape(-1)
        vals = (w[:, :, None] * n[:, None, :]).reshape(-1)
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.ncon, self.X0.size))

    def curvature_X(self, X, lam, n, t):
        """Σ λ ∇²gap (capsules held), as two sparse (3 N_X)² matrices: the
        points' — (I − n nᵀ − a aᵀ)/dist beside a cylinder, (I − n nᵀ)/dist at
        a cap — and the pieces' (central differences of the analytic gradient,
        6 × 6 each; their second derivative jumps where the closest point
        reaches a piece's end, so `solve` falls back to leaving them out)."""
        N3 = self.X0.size
        empty = sp.csr_matrix((N3, N3))
        if self.ncon == 0:
            return empty, empty
        P, Q, A, B = X[self.cp], X[self.cq], X[self.c0], X[self.c1]

        def assemble(idx, blocks, k):
            if idx.shape[0] == 0:
                return empty
            return sp.csr_matrix((blocks.reshape(-1), (np.repeat(idx, k, axis=1).reshape(-1),
                                                       np.tile(idx, (1, k)).reshape(-1))),
                                 shape=(N3, N3))
        pt = np.nonzero(self.point)[0]
        axis = B[pt] - A[pt]
        alen = np.linalg.norm(axis, axis=1)
        a = axis / np.maximum(alen, 1e-300)[:, None]
        tt, nn = t[pt], n[pt]
        along = ((tt > 0) & (tt < 1) & (alen > 0)).astype(float)
        dist = np.linalg.norm(P[pt] - (A[pt] + tt[:, None] * axis), axis=1)
        Hp = (np.eye(3) - nn[:, :, None] * nn[:, None, :]
              - along[:, None, None] * a[:, :, None] * a[:, None, :]) / dist[:, None, None]
        points = assemble(self.cp[pt, None] * 3 + np.arange(3), Hp * lam[pt, None, None], 3)
        sg = np.nonzero(~self.point)[0]
        eps = 1e-7
        Hs = np.zeros((sg.size, 6, 6))
        for c in range(6):
            grads = []
            for sign in (1.0, -1.0):
                p, q = P[sg].copy(), Q[sg].copy()
                (p if c < 3 else q)[:, c % 3] += sign * eps
                _, ns, ss, _ = segment_capsule_gap(p, q, A[sg], B[sg], self.cr[sg])
                grads.append(np.concatenate([(1 - ss)[:, None] * ns, ss[:, None] * ns], axis=1))
            Hs[:, :, c] = (grads[0] - grads[1]) / (2 * eps)
        Hs = 0.5 * (Hs + Hs.transpose(0, 2, 1)) * lam[sg, None, None]
        c6 = np.concatenate([self.cp[sg, None] * 3 + np.arange(3),
                             self.cq[sg, None] * 3 + np.arange(3)], axis=1)
        return points, assemble(c6, Hs, 6)

    def chains_state(self, X):
        """Pieces d, each chain's energy length L̃ = √(N Σ|d|²), tension,
        axial stiffness (0 when slack) and strain energy."""
        d = X[self.seg_q] - X[self.seg_p]
        E = np.bincount(self.seg_chain, _dot(d, d), minlength=self.n_chain)
        L = np.maximum(np.sqrt(self.pieces * E), 1e-300)
        if self.length_only:
            return d, L, np.ones(self.n_chain), np.zeros(self.n_chain), L.copy()
        lw = self.laws
        T, k = element_tension_and_stiffness(L, lw["rest"], lw["ea"], lw["string"],
                                             lw["toe_strain"], lw["toe_shape"])
        W = element_energy(L, lw["rest"], lw["ea"], lw["string"], lw["toe_strain"],
                           lw["toe_shape"])
        k = np.where(lw["string"] & (T <= 0), 0.0, k)
        return d, L, T, k, W

    def _teff(self, T):
        return T if self.length_only else T + np.where(self.laws["string"], self.laws["eps"], 0.0)

    def energy(self, X):
        _, L, T, _, W = self.chains_state(X)
        extra = 0.0 if self.length_only else self.laws["eps"] * np.sum(L[self.laws["string"]])
        return float(np.sum(W) + extra - np.sum(self.loads * X))

    def grad_hess(self, X):
        """∇Π (3 N_X), the sparse Hessian without the axial terms, ∇L̃ per chain
        (3 N_X, n_chain) and each chain's rank-one coefficient k − T/L̃."""
        d, L, T, k, _ = self.chains_state(X)
        teff = self._teff(T)
        w = (teff * self.pieces / L)[self.seg_chain]
        f = w[:, None] * d
        g = -self.loads.copy()
        np.add.at(g, self.seg_q, f)
        np.add.at(g, self.seg_p, -f)
        # T ∇²L̃ = T N/L̃ (the chain's Laplacian) − T/L̃ ∇L̃∇L̃ᵀ; a compressed rod
        # keeps only its axial term (a positive semidefinite Newton matrix)
        a = np.maximum(w, 0.0)
        i3 = np.arange(3)
        rows, cols, vals = [], [], []
        for (i, j, sgn) in ((self.seg_p, self.seg_p, 1), (self.seg_q, self.seg_q, 1),
                            (self.seg_p, self.seg_q, -1), (self.seg_q, self.seg_p, -1)):
            rows.append((i[:, None] * 3 + i3).reshape(-1))
            cols.append((j[:, None] * 3 + i3).reshape(-1))
            vals.append(np.repeat(sgn * a, 3))
        H = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(self.X0.size, self.X0.size))
        gl = ((self.pieces / L)[self.seg_chain])[:, None] * d
        gr = np.concatenate([(self.seg_q[:, None] * 3 + i3).reshape(-1),
                             (self.seg_p[:, None] * 3 + i3).reshape(-1)])
        gc = np.concatenate([np.repeat(self.seg_chain, 3)] * 2)
        G = sp.csr_matrix((np.concatenate([gl.reshape(-1), -gl.reshape(-1)]), (gr, gc)),
                          shape=(self.X0.size, self.n_chain))
        coef = k - np.maximum(teff, 0.0) / L
        return g.reshape(-1), H, G, coef

    def _newton(self, K, V, coef, rhs, damping):
        """Solve (K + damping I + V diag(coef) Vᵀ) dz = rhs (Woodbury on V)."""
        lu = splu((K + sp.diags(np.full(self.nz, damping))).tocsc())
        dz = lu.solve(rhs)
        use = (np.abs(coef) > 1e-14 * self.scale) & (np.abs(V).sum(axis=0) > 0)
        if use.any():
            Vt = V[:, use]
            Y = lu.solve(Vt)
            small = np.diag(1.0 / coef[use]) + Vt.T @ Y
            dz = dz - Y @ np.linalg.solve(small, Vt.T @ dz)
        return dz

    def solve(self, z0, tol=1e-10, max_iter=1500, patience=60, mu0=1e-4):
        """Interior-point iterations from a strictly feasible z0: (z, λ, info)
        with info's ``residual`` the largest unbalanced force (N) at the end."""
        z = np.array(z0, float)
        X = self.positions(z)
        gap, n, sp_, t = self.gaps(X)
        if np.any(gap <= 0):
            raise ValueError(f"start not outside the capsules (smallest gap {gap.min():.3g} mm)")
        mu_min = _MU_MIN * self.scale
        mu = max(mu0 * self.scale, mu_min)   # a refined level starts near the answer: small μ0
        lam = mu / gap
        rho = 1e-10
        best, since, restarts = np.inf, 0, 0
        info = dict(iterations=0, converged=False)
        it_mu = 0
        for it in range(max_iter):
            g, H, G, coef = self.grad_hess(X)
            J = self.jacobian_X(n, sp_, t) @ self.M if self.ncon else sp.csr_matrix((0, self.nz))
            gz = self.MT @ g
            err = np.abs(gz - J.T @ lam).max(initial=0.0) / self.scale
            comp = np.abs(lam * gap - mu).max(initial=0.0) / self.scale
            info.update(iterations=it, residual=err * self.scale, mu=mu)
            if mu <= mu_min * 1.0001 and err <= tol and comp <= 10 * _MU_MIN:
                info["converged"] = True
                break
            # at the final barrier, stop when the residual has not improved for
            # `patience` steps (round-off floor): reported, not converged
            if mu <= mu_min * 1.0001:
                if err < 0.5 * best:
                    best, since = err, 0
                else:
                    since += 1
                    if since >= patience and restarts < 2 and err > 1e3 * tol:
                        # stuck far from the answer: re-centre on a larger
                        # barrier and walk it down again
                        mu, restarts, best, since, rho, it_mu = 1e-6 * self.scale, restarts + 1, np.inf, 0, 1e-10, 0
                        lam = mu / gap
                        continue
                    if since >= patience:
                        info["stagnated"] = True
                        break
            if (max(err, comp) <= 10 * mu / self.scale or it_mu >= 50) and mu > mu_min * 1.0001:
                mu = max(mu_min, min(0.1 * mu, mu ** 1.5 / self.scale ** 0.5))
                it_mu = 0
                continue
            it_mu += 1
            K = self.MT @ H @ self.M
            Ks = [K]
            if self.ncon:
                K = K + J.T @ sp.diags(lam / gap) @ J
                # two Newton matrices: with the gaps' curvature (exact, needed
                # for the last digits) and without it (positive semidefinite,
                # robust while points slide far over a bone)
                Cp, Cs = self.curvature_X(X, lam, n, t)
                Kp = K - self.MT @ Cp @ self.M
                Ks = [Kp - self.MT @ Cs @ self.M, Kp]
            rhs = -(gz - J.T @ (mu / gap))
            V = (self.MT @ G).toarray()
            phi0 = self.energy(X) - mu * np.sum(np.log(gap))
            # Levenberg damping (N/mm), raised while the Newton step is cut short
            done = False
            while not done:
                for Kc in Ks:
                    try:
                        dz = self._newton(Kc, V, coef, rhs, rho * self.scale)
                    except RuntimeError:
                        # a pivot exactly 0 (SuperLU: "Factor is exactly singular";
                        # met once, on a finger with the transverse band): no
                        # step from this matrix, so the damping rises
                        alpha = 0.0
                        continue
                    slope = float(-rhs @ dz)
                    # a trust region: no point moves more than `step_cap` per step
                    # (a slack string's node would fall to the next contact at once)
                    move = np.abs(self.M @ dz).max(initial=0.0)
                    full = min(1.0, self.step_cap / move) if move > 0 else 1.0
                    alpha = full if slope < 0 and move > 0 else 0.0
                    for _ in range(10 if slope < 0 else 0):
                        Xn = self.positions(z + alpha * dz)
                        gn, nn, sn, tn = self.gaps(Xn)
                        if np.all(gn > (1 - _TAU) * gap):
                            phin = self.energy(Xn) - mu * np.sum(np.log(gn))
                            if phin <= phi0 + 1e-4 * alpha * slope + 1e-15 * abs(phi0):
                                break
                        alpha *= 0.5
                    else:
                        alpha = 0.0
                    if alpha >= 0.25 * full or rho >= 1e6:
                        done = True
                        break
                if not done:
                    rho *= 10.0
            if alpha == 0.0:
                if restarts < 3:   # no descent even heavily damped: re-centre
                    mu = max(mu, 1e-6 * self.scale)
                    restarts, best, since, rho, it_mu = restarts + 1, np.inf, 0, 1e-10, 0
                    lam = mu / gap
                    continue
                info["stalled"] = True
                break
            if alpha == full:
                rho = max(rho / 10.0, 1e-14)
            dlam = (mu - lam * gap - lam * (J @ dz)) / gap
            z = z + alpha * dz
            X, gap, n, sp_, t = Xn, gn, nn, sn, tn
            if self.ncon:
                neg = dlam < 0
                ad = min(1.0, float(np.min(-_TAU * lam[neg] / dlam[neg]))) if neg.any() else 1.0
                lam = np.clip(lam + ad * dlam, mu / gap / _KAPPA, mu / gap * _KAPPA)
        info["min_gap"] = float(gap.min(initial=np.inf))
        return z, lam, info

    def support_forces(self, X, lam):
        """∇Π − Jᵀλ at every point (N_X, 3) (N): ≈ 0 at free points, the
        support's force on the network at held points; and the contact force
        each capsule receives from the network, −Σ λ n (n_caps, 3) (N)."""
        g = self.grad_hess(X)[0]
        forces = np.zeros((int(self.cc.max(initial=-1)) + 1, 3))
        if self.ncon:
            _, n, s, t = self.gaps(X)
            g = g - self.jacobian_X(n, s, t).T @ lam
            np.add.at(forces, self.cc, -lam[:, None] * n)
        return g.reshape(-1, 3), forces


def _free_map(n_points, free_rows, plane_rows=()):
    """Sparse M (3 N_X, nz): free rows move in x, y, z; plane rows (row, normal)
    in two directions of their plane."""
    rows, cols, vals = [], [], []
    col = 0
    for i in free_rows:
        for a in range(3):
            rows.append(3 * i + a); cols.append(col); vals.append(1.0); col += 1
    for i, normal in plane_rows:
        normal = np.asarray(normal, float) / np.linalg.norm(normal)
        e1 = _perpendicular(normal)
        for e in (e1, np.cross(normal, e1)):
            rows.extend(3 * i + np.arange(3)); cols.extend([col] * 3); vals.extend(e); col += 1
    return sp.csr_matrix((vals, (rows, cols)), shape=(3 * n_points, col))


def _resample(poly, n):
    """n interior points evenly spaced by arc length along a polyline (K, 3),
    ends kept: (n + 2, 3)."""
    poly = np.asarray(poly, float)
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
    if cum[-1] == 0:
        return np.linspace(poly[0], poly[-1], n + 2)
    targets = np.linspace(0, cum[-1], n + 2)
    return np.stack([np.interp(targets, cum, poly[:, a]) for a in range(3)], axis=1)


def _midpoints(poly):
    """The polyline with the midpoint of every piece inserted (h halves)."""
    out = np.empty((2 * len(poly) - 1, 3))
    out[0::2], out[1::2] = poly, 0.5 * (poly[1:] + poly[:-1])
    return out


def _richardson(coarse, fine):
    """Limit of a quantity with an error ∝ h² from levels h and h/2."""
    return fine + (np.asarray(fine) - np.asarray(coarse)) / 3.0


def _end_tangent(poly, on_surface):
    """Unit direction the path leaves poly[0]: the first piece, or (an end on a
    bone, the path curving from it) the one-sided second-order difference."""
    d = poly[1] - poly[0] if not on_surface or len(poly) < 3 else (
        -3 * poly[0] + 4 * poly[1] - poly[2])
    return d / np.linalg.norm(d)


def _piece_pairs(chains, X, caps, held):
    """Constraints (p, q, capsule, radius) of every piece of every chain against
    every capsule (indices into X).  A piece leaving a held point that lies on
    (or in) a bone may start on its surface: its limit there is that point's
    own distance less 1e-6 mm (no limit when the point is on the axis)."""
    pairs = []
    near = {}
    for c, (ia, ib, r) in enumerate(caps):
        for i in np.nonzero(held)[0]:
            d = _point_gap(X[i:i + 1], (X[ia], X[ib], r))[0][0] + r
            if d < r + 1e-6:
                near[(int(i), c)] = d - 1e-6
    for chain in chains:
        for p, q in zip(chain[:-1], chain[1:]):
            for c, (_, _, r) in enumerate(caps):
                rr = min(r, near.get((int(p), c), np.inf), near.get((int(q), c), np.inf))
                if rr > 0:
                    pairs.append((int(p), int(q), c, rr))
    return pairs


def _clear_pieces(X, movable, caps, pairs, margin=0.02):
    """Push the movable ends of pieces that touch or cut a capsule outward
    (along the normal at their closest point) until every piece clears it by
    ``margin`` × its radius: the interior-point start must be strictly feasible."""
    if not pairs:
        return X
    X = X.copy()
    cp, cq, cc, cr = (np.array(v) for v in zip(*pairs))
    cp, cq, cc = cp.astype(int), cq.astype(int), cc.astype(int)
    c0 = np.array([caps[c][0] for c in cc], int)
    c1 = np.array([caps[c][1] for c in cc], int)
    full = np.array([caps[c][2] for c in cc], float)
    for _ in range(500):
        g, n, s, _ = segment_capsule_gap(X[cp], X[cq], X[c0], X[c1], cr)
        # pieces clear by a margin; a contact node only has to be outside
        need = np.where(cp == cq, 1e-9 * full, margin * np.minimum(full, cr) * 0.5)
        # a piece leaving a fixed or contact point near the bone clears it by
        # half that point's own gap (it cannot do better there)
        for e in (cp, cq):
            ge = segment_capsule_gap(X[e], X[e], X[c0], X[c1], cr)[0]
            need = np.where(~movable[e], np.minimum(need, 0.5 * np.maximum(ge, 1e-12)), need)
        bad = np.nonzero(g < need)[0]
        if bad.size == 0:
            return X
        for j in bad:
            push = margin * full[j] - g[j]
            ends = [(cp[j], 1 - s[j]), (cq[j], s[j])]
            ends = [(e, w) for e, w in ends if movable[e]]
            if not ends:
                raise ValueError(f"a piece between two held points cuts a bone (points {cp[j]}, {cq[j]}, capsule {cc[j]}, gap {g[j]:.3g} mm)")
            for e, w in ends:
                X[e] += push * (max(w, 0.3) if len(ends) == 2 else 1.0) * n[j]
    raise ValueError("could not build a start path outside the capsules")


# ------------------------------------------------------------------ shortest path
def shortest_path(a, b, capsules, n_points: int = 15, tol: float = 1e-7, start=None,
                  max_levels: int = 7, min_levels: int = 3):
    """The locally shortest path from point a to point b (mm) outside capsules.

    ``capsules``: list of ``(p0, p1, radius)`` (mm; p0 == p1 is a sphere).  The
    path is a polyline of ``n_points`` interior points kept outside every
    capsule, started from the chord pushed out of the capsules (round one
    side) or from ``start`` (a polyline from a to b, resampled), and refined
    by midpoint insertion (n → 2n + 1) until two successive Richardson limits
    of its length agree to ``tol`` (mm).  Returns a dict: ``length`` (mm, the
    limit), ``length_polyline`` (mm, finest level's L̃), ``error`` (mm, change
    of the limit over the last level), ``tangent_a`` / ``tangent_b`` (unit
    directions the path leaves a and leaves b), ``points`` (finest polyline,
    (n + 2, 3) mm), ``levels`` (list of (n, L̃))."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    caps = [(np.asarray(p0, float), np.asarray(p1, float), float(r)) for p0, p1, r in capsules]
    ends_gap = outside_capsules(np.stack([a, b]), caps)
    if np.any(ends_gap < -1e-9):
        raise ValueError("an end point lies inside a capsule")
    poly = np.linspace(a, b, n_points + 2) if start is None else _resample(start, n_points)
    movable = np.ones(len(poly), bool)
    movable[[0, -1]] = False
    poly = _push_out(poly, movable, caps, dome=start is None)
    levels, limits, err = [], [], np.inf
    for level in range(max_levels):
        if level:
            poly = _midpoints(poly)   # halves of pieces outside the capsules are outside
        poly, length = _shortest_polyline(poly, caps, 1e-4)
        levels.append((len(poly) - 2, length))
        if level:
            limits.append(float(_richardson(levels[-2][1], length)))
        if len(limits) >= 2:
            err = abs(limits[-1] - limits[-2])
            if err <= tol and level + 1 >= min_levels:
                break
    on = ends_gap < 1e-6
    return dict(length=limits[-1] if limits else levels[-1][1], length_polyline=levels[-1][1],
                error=err, tangent_a=_end_tangent(poly, on[0]),
                tangent_b=_end_tangent(poly[::-1], on[1]), points=poly, levels=levels)


def _shortest_polyline(poly, caps, mu0=1e-4):
    """Minimise one polyline's L̃ (ends held) with every piece outside the
    capsules; returns (points, L̃)."""
    K = len(poly)
    X0 = np.vstack([poly] + [np.stack([c0, c1]) for c0, c1, _ in caps])
    cap_rows = [(K + 2 * c, K + 2 * c + 1, r) for c, (_, _, r) in enumerate(caps)]
    held = np.ones(len(X0), bool)
    held[1:K - 1] = False
    chain = np.arange(K)
    pairs = _piece_pairs([chain], X0, cap_rows, held)
    X0 = _clear_pieces(X0, ~held, cap_rows, pairs)
    M = _free_map(len(X0), range(1, K - 1))
    prob = _Problem(X0, M, [chain], {}, cap_rows, pairs, None, 1.0, length_only=True)
    z, _, info = prob.solve(np.zeros(M.shape[1]), tol=1e-9, mu0=mu0)
    if not info["converged"] and not info["residual"] <= 1e-6:   # a round-off floor is fine
        raise RuntimeError(f"shortest path did not converge ({info})")
    X = prob.positions(z)
    return X[:K], float(prob.chains_state(X)[1][0])


# ---------------------------------------------------------------- network solve
def _network_setup(model: Model, loads, start, rest_length):
    """Topology, laws, held/plane/contact nodes and start paths of the named
    elements on the user nodes (string particles, where a model still has
    them, only seed the start paths)."""
    nu = model.n_user_nodes
    x_all = np.array(model.positions if start is None else start, float)
    x = x_all[:nu].copy()
    F = np.array(model.loads if loads is None else loads, float)[:nu]
    rest = np.array(model.named_rest_lengths() if rest_length is None else rest_length, float)
    caps = [(int(i), int(j), float(r)) for (i, j), r in zip(model.bone_nodes, model.bone_radius)]
    held = np.array(model.fixed[:nu], bool)
    for i, j, _ in caps:   # the bones' end nodes are given (the finger's joints are fixed)
        held[[i, j]] = True
    planar = np.any(model.plane_normal[:nu] != 0, axis=1) & ~held
    for i in np.nonzero(planar)[0]:   # start on the plane
        nrm = model.plane_normal[i] / np.linalg.norm(model.plane_normal[i])
        x[i] -= ((x[i] - model.plane_point[i]) @ nrm) * nrm
    contact = np.array(model.contact[:nu], bool) & ~held
    cap_xyz = [(x[i], x[j], r) for i, j, r in caps]
    for i in np.nonzero(contact)[0]:   # a junction starts just outside the bones
        x[i] = _push_out(np.stack([x[i], x[i], x[i]]), np.array([False, True, False]), cap_xyz,
                         margin=1e-3, dome=False)[1]
    elements = []
    for k, e in enumerate(model.elements):
        path = np.asarray(model.paths[k], int)
        ia, ib = int(path[0]), int(path[-1])
        seed = x_all[path] if len(x_all) == model.n_nodes and len(path) > 2 else None
        elements.append(dict(k=k, a=ia, b=ib, string=e.kind == STRING, seed=seed,
                             bone=e.kind == BONE))
    ea = np.array([e.modulus * e.area for e in model.elements])
    laws = dict(rest=rest, ea=ea, string=np.array([e.kind == STRING for e in model.elements]),
                toe_strain=np.array([e.toe_strain for e in model.elements], float),
                toe_shape=np.array([e.toe_shape for e in model.elements], float))
    return x, F, caps, held, planar, contact, elements, laws


def _network_level(model, x, F, caps, held, planar, contact, elements, laws, polys, tol,
                   mu0=1e-4, accept=1e-4):
    """One interior-point solve of the whole network with the given string
    polylines (interior points only): (result dict, polylines)."""
    nu = len(x)
    blocks, chains, offset = [x], [], nu
    for el, poly in zip(elements, polys):
        if el["string"]:
            chains.append(np.r_[el["a"], offset + np.arange(len(poly)), el["b"]])
            blocks.append(poly)
            offset += len(poly)
        else:
            chains.append(np.array([el["a"], el["b"]]))
    X0 = np.vstack(blocks)
    free = [i for i in range(nu) if not held[i] and not planar[i]] + list(range(nu, len(X0)))
    plane_rows = [(i, model.plane_normal[i]) for i in np.nonzero(planar)[0]]
    M = _free_map(len(X0), free, plane_rows)
    pairs = [(int(i), int(i), c, caps[c][2]) for i in np.nonzero(contact)[0]
             for c in range(len(caps))]
    movable = np.ones(len(X0), bool)
    movable[:nu] = False
    strings = [c for c, el in zip(chains, elements) if el["string"]]
    pairs += _piece_pairs(strings, X0, caps, np.r_[held, np.zeros(len(X0) - nu, bool)])
    X0 = _clear_pieces(X0, movable, caps, pairs)
    loads = np.zeros_like(X0)
    loads[:nu] = F
    scale = max(float(np.abs(F).max(initial=0.0)), 1.0)
    lw = dict(laws, eps=1e-9 * scale)
    prob = _Problem(X0, M, chains, lw, caps, pairs, loads, scale)
    z, lam, info = prob.solve(np.zeros(M.shape[1]), tol=tol, mu0=mu0)
    X = prob.positions(z)
    _, L, T, _, _ = prob.chains_state(X)
    support, bone_force = prob.support_forces(X, lam)
    reaction = np.where((held | planar)[:, None], support[:nu], 0.0)
    free_force = np.abs(support[nu:]).max(initial=0.0)
    moving = ~(held | planar)
    free_force = max(free_force, np.abs(support[:nu][moving]).max(initial=0.0))
    for i in np.nonzero(planar)[0]:   # in-plane imbalance of a plane-held node
        nrm = model.plane_normal[i] / np.linalg.norm(model.plane_normal[i])
        free_force = max(free_force, float(np.linalg.norm(support[i] - (support[i] @ nrm) * nrm)))
    contact_force = np.zeros((len(caps), 3))
    contact_force[:len(bone_force)] = bone_force
    def unit(v):
        return v / max(np.linalg.norm(v), 1e-300)
    tangent = np.array([[unit(X[c[1]] - X[c[0]]), unit(X[c[-2]] - X[c[-1]])] for c in chains])
    out = dict(positions=X[:nu].copy(), tension=T.copy(), length=L.copy(), reaction=reaction,
               tangent=tangent,
               contact_force=contact_force, paths=[X[c].copy() for c in chains],
               residual=float(free_force),
               converged=bool(info["converged"] or free_force <= accept * scale),
               iterations=info["iterations"], min_gap=info["min_gap"])
    new_polys = [X[c[1:-1]].copy() if el["string"] else None for el, c in zip(elements, chains)]
    return out, new_polys


def solve_network(model: Model, loads=None, start=None, rest_length=None, n_points: int = 31,
                  levels: int = 2, tol: float = 1e-7, accept: float = 1e-4):
    """Equilibrium of one network with exact strings, by constrained minimum
    potential energy over the free user nodes and every string's path points.

    Π = Σ_strings W(L̃) + Σ_rods,bones W(L) − Σ F·x (W the element energy of
    `ti_tendon.physics`: linear or toe law, tension-only for strings), with
    fixed nodes held at their start positions, plane-held nodes on their
    plane, every free contact node and every path point outside every bone
    capsule (the bones' end nodes are held where they start).  Only *named*
    elements and *user* nodes are unknowns: a string runs from the first to
    the last node of ``model.paths[k]``; particles of a segmented string (if
    the model still has them and ``start`` covers them) only seed its path.

    ``loads`` (n_user or n_nodes, 3) N, default the model's; ``start`` node
    positions (n_user or n_nodes, 3) mm, default the model's; ``rest_length``
    per named element (mm).  Each string gets ``n_points`` interior points,
    doubled (2n + 1) ``levels`` − 1 times; the results of the last two levels
    are extrapolated in h².  Returns a dict (all extrapolated except paths):
    ``positions`` (n_user, 3) mm; ``tension`` (n_elements,) N (strings: the
    one tension of each; rods and bones: axial force); ``length``
    (n_elements,) mm; ``paths`` list per named element of (K, 3) points from
    its first node to its last (finest level); ``tangent`` (n_elements, 2, 3)
    the unit directions each element leaves its first and its last node along
    (finest level: the force on an end node is T times it); ``reaction``
    (n_user, 3) N, the supports' force on the network at fixed (and
    bone-end) nodes and the plane's force at plane-held nodes, bone contact
    shares included by the lever rule (Σ reactions + Σ loads = 0);
    ``contact_force`` (n_bones, 3) N
    on each bone from the strings and nodes pressing on it; ``residual`` N the
    largest unbalanced force of the finest level; ``change`` the largest
    change of a tension between the last two levels (N, an error bound of the
    coarse level); ``converged`` (the last two levels: the interior point met
    ``tol``, or stopped with the largest unbalanced force ≤ ``accept`` × the
    largest load — a kink where a contact switches can stall the last
    digits, far below the discretisation error); ``levels`` (per
    level: n_points, iterations, residual, converged)."""
    x, F, caps, held, planar, contact, elements, laws = _network_setup(model, loads, start,
                                                                       rest_length)
    cap_xyz = [(x[i], x[j], r) for i, j, r in caps]
    polys = []
    for el in elements:
        if not el["string"]:
            polys.append(None)
            continue
        seed = el["seed"]
        line = (np.linspace(x[el["a"]], x[el["b"]], n_points + 2) if seed is None
                else _resample(np.vstack([x[el["a"]], seed[1:-1], x[el["b"]]]), n_points))
        mov = np.ones(len(line), bool)
        mov[[0, -1]] = False
        polys.append(_push_out(line, mov, cap_xyz, dome=seed is None)[1:-1])
    results = []
    for level in range(levels):
        if level:
            x = results[-1]["positions"]
            polys = [None if p is None else _midpoints(np.vstack([x[el["a"]], p, x[el["b"]]]))[1:-1]
                     for el, p in zip(elements, polys)]
        res, polys = _network_level(model, x, F, caps, held, planar, contact, elements, laws,
                                    polys, tol, 1e-4, accept)
        res["n_points"] = len(next((p for p in polys if p is not None), []))
        results.append(res)
    out = dict(results[-1])
    if len(results) >= 2:
        c, f = results[-2], results[-1]
        for key in ("positions", "tension", "length", "reaction", "contact_force"):
            out[key] = _richardson(c[key], f[key])
        out["change"] = float(np.abs(f["tension"] - c["tension"]).max(initial=0.0))
    else:
        out["change"] = np.nan
    # a coarse level may stop short (it only seeds the next): the answer
    # stands on the last two
    out["converged"] = all(r["converged"] for r in results[-2:])
    out["levels"] = [dict(n_points=r["n_points"], iterations=r["iterations"],
                          residual=r["residual"], converged=r["converged"]) for r in results]
    return out

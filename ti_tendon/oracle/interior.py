"""The oracle's one minimiser (`ti_tendon.oracle`): a primal–dual interior-point
method with a log barrier on every piece–capsule and node–capsule gap, sparse
Newton steps, Levenberg damping, a trust region and Armijo backtracking.
Units: mm, N, N·mm."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..physics import element_law
from .geometry import _dot, segment_capsule_gap

_TAU = 0.995          # fraction-to-boundary rule of the interior point steps
_KAPPA = 1e10         # how far a multiplier may leave μ / gap (centrality)
_MU_MIN = 1e-13       # final barrier parameter, relative to the force scale (N·mm / N)


class _Problem:
    """min Π(X) over the free coordinates z (X = X0 + M z, M sparse) subject to
    gap(point, capsule) > 0 for the listed pairs, by a primal–dual interior
    point method.

    ``chains``: polylines (index arrays into X, first to last point), each an
    element with the law ``laws`` (arrays per chain: rest, ea, string,
    law, law_params; eps a vanishing virtual tension that keeps slack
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
        T, k, W = element_law(L, lw["rest"], lw["ea"], lw["string"], lw["law"],
                              lw["law_params"])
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
            alpha, full, dz, (Xn, gn, nn, sn, tn), rho = self._damped_step(
                z, X, gap, Ks, V, coef, rhs, rho, phi0, mu)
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

    def _damped_step(self, z, X, gap, Ks, V, coef, rhs, rho, phi0, mu):
        """The Newton step with a backtracking search on the barrier energy,
        Levenberg damping ``rho`` raised until a step of at least a quarter of
        the trust region's is accepted: (alpha, full, dz, the new point's
        (X, gaps, normals, support points, t), rho)."""
        alpha, full, dz = 0.0, 1.0, None
        new = (X, gap, None, None, None)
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
                    new = (Xn, gn, nn, sn, tn)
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
        return alpha, full, dz, new, rho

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

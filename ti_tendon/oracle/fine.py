"""A fine-polyline oracle for exact strings over capsules, and a check of a
kernel network against it (`ti_tendon.oracle`).

Why: the older oracle (`solve_network`, a circumscribed polyline solved by an
interior point with the nodes) carries its own discretisation error, measured
0.05–0.4 N on flexed finger cases — as large as the 1e-3 × Tmax the kernel is
held to.  This one resolves a string to ~1e-8 mm, so what is left of a
difference is the kernel's.

Method.  One string, ends held (`fine_path`): the locally shortest path
outside a set of capsules (segment p0–p1 and radius r; p0 = p1 a sphere) is
approximated by a polyline A = p_0, p_1 … p_N = B whose *vertices* lie outside
every capsule (inscribed in the curved parts), minimising the discrete
geodesic energy E = ½ Σ |p_{i+1} − p_i|² (its minimiser is evenly spaced, so
points do not slide along straight pieces).  An active-set SQP solves it:
Newton on the KKT system of the active vertex–capsule contacts with the exact
Lagrangian Hessian (the capsule's curvature), sparse LU, steps capped at half
a piece, violators added, contacts with a negative multiplier released at
convergence.  It is warm-started from a given polyline (e.g. the kernel's
sampled path), then refined N → 2N (midpoints, re-solved) over ``levels``;
the length and end tangents of the last two levels are extrapolated in h²
(Richardson), and the change of that limit from the previous pair is the
error estimate.  An end on a capsule surface takes its tangent from a
one-sided second-order difference (the first piece of an inscribed polyline
cuts into the bone by O(h)).

Network (`NetworkCheck`): from a kernel `Result`, either (1) the residual of
the kernel's node positions under the oracle's string lengths, tensions
(`ti_tendon.physics` law) and end tangents (`residual_check`), or (2) the
equilibrium of the free nodes solved again with the oracle's strings
(`outer_solve`: Newton on generalised coordinates — plane-held nodes in their
plane, contact nodes on their bone's surface).

Measured on closed forms — a planar tangent–arc–tangent over a cylinder, a
helix, a great circle over a capsule's end sphere, a path starting on the
surface — with the default levels 256 … 2048: length within 3e-9 mm, end
tangent within 1.5e-7 (128 … 512, the tests' ladder: 8e-7 mm, 6e-6).  The
estimate ``L_err`` exceeds the true error 16–90× at 128 … 512; near 1e-9
mm it is not a bound (an error floor of ~2e-9 mm remains, its cause not
pinned down).  On the 24 finger cases of the
default variant the oracle's ``L_err`` is ≤ 1e-7 mm (≤ 1e-8 of the largest
tension) and the kernel agrees with it to ≤ 2.6e-6 of the largest tension
and ≤ 4.9e-4 mm in node position.

Known limits.  Nodes carrying no force (a node between slack strings) are
not unique: their positions can differ from the kernel's with no force
error.  The outer solve holds the kernel's contact set (each contact node on
the one bone `Result.contact_bone` names; a second crease bone is not held)
and reports what would break it (`pull`, `min_gap_free`) instead of
searching for another.  The solution is the local minimum nearest the warm
start.  Capsule and sphere bones only (no infinite cylinders).

It shares no code with `ti_tendon.paths`, `ti_tendon.wrapping` or the
kernels; from `ti_tendon.physics` it takes the element law only.  Units: mm,
N.  ``python -m ti_tendon.studies.oracle_check [case indices]`` checks the finger
cases.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..model import STRING, law_arrays
from ..physics import element_tension_and_stiffness
from .network import _end_tangent, _midpoints, _resample, _richardson

LEVELS = (256, 512, 1024, 2048)
# a contact pulls (and is released) where its multiplier is below −PULL_TOL × the
# problem's scale (mm; a multiplier is a force on a vertex of ½Σ|Δp|², mm: ~1e-4
# on the finger's finest paths): a vertex resting on a capsule with no force has
# a multiplier of round-off, ~1e-15, of either sign — released and caught again
# on each pass, one of the finger's paths cycled for 200 iterations (with Taichi
# started in the process: its floating-point settings change NumPy's last bits)
PULL_TOL = 1e-12


class NotConverged(RuntimeError):
    """The active-set SQP of one polyline did not converge."""


# ---------------------------------------------------------------- capsule geometry
def _capsule_eval(p, a, b, r):
    """Points p (K, 3) against the capsule a–b of radius r: gap (K,) mm,
    outward unit normal (K, 3), distance to the axis segment rho (K,), whether
    the closest axis point is inside the segment (the cylindrical part) (K,),
    and that closest axis point (K, 3)."""
    ab = b - a
    L2 = ab @ ab
    t = ((p - a) @ ab) / L2 if L2 > 0 else np.zeros(len(p))
    on_cylinder = (t > 0) & (t < 1)
    foot = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    d = p - foot
    rho = np.linalg.norm(d, axis=1)
    normal = d / np.maximum(rho, 1e-300)[:, None]
    return rho - r, normal, rho, on_cylinder, foot


def _gap_hessian(normal, rho, on_cylinder, axis):
    """Hessian of the gap (K, 3, 3): (I − nnᵀ − uuᵀ)/rho on the cylindrical
    part (u the axis), (I − nnᵀ)/rho on an end sphere."""
    nn = normal[:, :, None] * normal[:, None, :]
    uu = np.where(on_cylinder[:, None, None], np.outer(axis, axis)[None], 0.0)
    return (np.eye(3)[None] - nn - uu) / rho[:, None, None]


def _project_out(points, caps, sweeps=50):
    """Points moved radially onto the surface of any capsule they are inside."""
    p = points.copy()
    for _ in range(sweeps):
        moved = False
        for a, b, r in caps:
            gap, normal, _, _, foot = _capsule_eval(p, a, b, r)
            inside = gap < 0
            if inside.any():
                p[inside] = foot[inside] + r * normal[inside]
                moved = True
        if not moved:
            break
    return p


# ---------------------------------------------------------------- one polyline
def _kkt_matrix(laplacian, X, caps, axes, active, lam):
    """The KKT matrix of the active contacts and their gaps: ([[H, Aᵀ], [A, 0]],
    gaps), H the Lagrangian Hessian (the energy's Laplacian less λ × the gap
    curvature), A the active gaps' gradients (their normals)."""
    M = len(X)
    rows, cols = np.nonzero(active)
    n_active = len(rows)
    gaps = np.zeros(n_active)
    normals = np.zeros((n_active, 3))
    blocks = np.zeros((n_active, 3, 3))
    for c, (a, b, r) in enumerate(caps):
        mine = cols == c
        if mine.any():
            gap, normal, rho, on_cyl, _ = _capsule_eval(X[rows[mine]], a, b, r)
            gaps[mine], normals[mine] = gap, normal
            blocks[mine] = -lam[rows[mine], c][:, None, None] * _gap_hessian(
                normal, rho, on_cyl, axes[c])
    dof = 3 * rows[:, None] + np.arange(3)                       # (n_active, 3)
    curvature = sp.csr_matrix((blocks.ravel(), (np.repeat(dof, 3, axis=1).ravel(),
                                                np.tile(dof, (1, 3)).ravel())),
                              shape=(3 * M, 3 * M))
    A = sp.csr_matrix((normals.ravel(), (np.repeat(np.arange(n_active), 3), dof.ravel())),
                      shape=(n_active, 3 * M))
    return sp.bmat([[laplacian + curvature, A.T], [A, None]], format="csc"), gaps


def _solve_polyline(P, caps, max_iter=200, tol=1e-12):
    """Minimise ½ Σ |p_{i+1} − p_i|² over the interior vertices of P (N + 1, 3),
    ends held, every interior vertex outside every capsule.  Returns (P,
    info): ``iterations``, ``active`` contacts, ``kkt`` (largest stationarity
    residual, mm), ``lam_min`` (smallest active multiplier), ``min_gap`` (mm)."""
    P = np.array(P, float)
    M = len(P) - 2                     # interior vertices
    if M <= 0 or not caps:             # nothing to move, or the evenly spaced chord
        out = P if M <= 0 else np.linspace(P[0], P[-1], len(P))
        return out, dict(iterations=0, active=0, kkt=0.0, lam_min=0.0, min_gap=np.inf)
    axes = [(b - a) / max(np.linalg.norm(b - a), 1e-300) for a, b, _ in caps]
    X = _project_out(P[1:-1], caps)
    active = np.stack([_capsule_eval(X, a, b, r)[0] < 1e-10 for a, b, r in caps], axis=1)
    lam = np.zeros(active.shape)
    laplacian = sp.kron(sp.diags([-np.ones(M - 1), 2.0 * np.ones(M), -np.ones(M - 1)],
                                 [-1, 0, 1]), sp.eye(3), format="csr")
    scale = max(1.0, np.abs(P).max())
    piece = np.linalg.norm(np.diff(P, axis=0), axis=1).mean()
    full_steps = []                    # step sizes of steps that added no contact
    for it in range(1, max_iter + 1):
        full = np.vstack([P[:1], X, P[-1:]])
        grad = (2 * full[1:-1] - full[:-2] - full[2:]).reshape(-1)
        K, gaps = _kkt_matrix(laplacian, X, caps, axes, active, lam)
        sol = spla.spsolve(K, np.r_[-grad, -gaps])
        if not np.all(np.isfinite(sol)):
            raise NotConverged("KKT solve failed")
        d = sol[:3 * M].reshape(M, 3)
        dmax = np.abs(d).max(initial=0.0)
        step = min(1.0, 0.5 * piece / dmax) if dmax > 0 else 1.0   # at most half a piece
        X = X + step * d
        rows, cols = np.nonzero(active)   # multipliers move with the step (the solve gives −λ)
        lam_old = lam[rows, cols]
        lam[:] = 0.0
        lam[rows, cols] = lam_old + step * (-sol[3 * M:] - lam_old)
        for _ in range(3):             # the active vertices back onto their surfaces
            for c, (a, b, r) in enumerate(caps):
                on = np.nonzero(active[:, c])[0]
                if on.size:
                    _, normal, _, _, foot = _capsule_eval(X[on], a, b, r)
                    X[on] = foot + r * normal
        added = 0
        for c, (a, b, r) in enumerate(caps):
            new = (_capsule_eval(X, a, b, r)[0] < -1e-13) & ~active[:, c]
            active[new, c] = True
            added += int(new.sum())
        if added:
            X = _project_out(X, caps)
            continue
        full_steps.append(dmax)
        # Newton's steps stop shrinking at the round-off floor
        stalled = (len(full_steps) >= 4 and dmax < 1e-10 * scale
                   and dmax >= 0.5 * min(full_steps[-4:-1]))
        if step == 1.0 and (dmax < tol * scale or stalled):
            pulling = active & (lam < -PULL_TOL * scale)
            if not pulling.any():
                break
            active &= ~pulling
            lam[pulling] = 0.0
    else:
        raise NotConverged(f"no convergence in {max_iter} iterations")
    out = np.vstack([P[:1], X, P[-1:]])
    stationarity = 2 * out[1:-1] - out[:-2] - out[2:]
    for c, (a, b, r) in enumerate(caps):
        stationarity -= lam[:, c][:, None] * _capsule_eval(X, a, b, r)[1]
    min_gap = min(_capsule_eval(X, a, b, r)[0].min() for a, b, r in caps)
    return out, dict(iterations=it, active=int(active.sum()),
                     kkt=float(np.abs(stationarity).max(initial=0.0)),
                     lam_min=float(lam[active].min(initial=0.0)), min_gap=float(min_gap))


def _measures(P, caps):
    """Length (mm) and the unit directions the polyline leaves P[0] and P[-1]."""
    on_surface = [any(abs(_capsule_eval(P[[i]], a, b, r)[0][0]) < 1e-9 for a, b, r in caps)
                  for i in (0, -1)]
    length = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
    return length, _end_tangent(P, on_surface[0]), _end_tangent(P[::-1], on_surface[1])


def fine_path(a, b, capsules, start=None, levels=LEVELS, return_points=False) -> dict:
    """The locally shortest path from a to b (mm) outside ``capsules``
    (``(p0, p1, radius)``, mm; p0 = p1 a sphere), nearest ``start`` (a
    polyline from a to b, resampled evenly; default the chord).

    ``levels``: numbers of pieces, each the double of the previous.  Returns a
    dict: ``L`` (mm, Richardson limit of the last two levels), ``ta`` / ``tb``
    (unit directions the path leaves a / leaves b, extrapolated likewise),
    ``L_err`` (mm) and ``t_err`` (unit-vector distance): the change of the
    limit from the previous pair of levels (with two levels, the change of
    the raw values, an overestimate; with one, NaN); ``levels``: per level a
    dict of ``N``, ``L``, ``ta``, ``tb`` and the solver's ``iterations``,
    ``active``, ``kkt``, ``lam_min``, ``min_gap``; ``points`` (N + 1, 3) the
    finest polyline if ``return_points``.  Raises `NotConverged`."""
    if any(n != 2 * m for m, n in zip(levels[:-1], levels[1:])):
        raise ValueError(f"each level must double the previous one, got {levels}")
    a, b = np.asarray(a, float), np.asarray(b, float)
    caps = [(np.asarray(p0, float), np.asarray(p1, float), float(r)) for p0, p1, r in capsules]
    start = np.linspace(a, b, 3) if start is None else np.array(start, float)
    start[0], start[-1] = a, b
    P = _resample(start, levels[0] - 1)
    records = []
    for k, n in enumerate(levels):
        if k:
            P = _midpoints(P)
        P, info = _solve_polyline(P, caps)
        L, ta, tb = _measures(P, caps)
        records.append(dict(N=n, L=L, ta=ta, tb=tb, **info))
    out = dict(levels=records)
    if return_points:
        out["points"] = P
    if len(records) == 1:
        out.update(L=L, ta=ta, tb=tb, L_err=np.nan, t_err=np.nan)
        return out

    def limit(key, last):
        return _richardson(records[last - 1][key], records[last][key])

    def unit(v):
        return v / np.linalg.norm(v)

    out.update(L=float(limit("L", -1)), ta=unit(limit("ta", -1)), tb=unit(limit("tb", -1)))
    if len(records) >= 3:
        out["L_err"] = float(abs(out["L"] - limit("L", -2)))
        out["t_err"] = float(max(np.linalg.norm(out["ta"] - unit(limit("ta", -2))),
                                 np.linalg.norm(out["tb"] - unit(limit("tb", -2)))))
    else:
        out["L_err"] = float(abs(records[1]["L"] - records[0]["L"]))
        out["t_err"] = float(max(np.linalg.norm(records[1]["ta"] - records[0]["ta"]),
                                 np.linalg.norm(records[1]["tb"] - records[0]["tb"])))
    return out


# ---------------------------------------------------------------- a kernel network
class NetworkCheck:
    """Network ``b`` of a kernel `Result` (exact strings, capsule or sphere
    bones) against the fine-polyline oracle: `residual_check` and
    `outer_solve`.  Everything the kernel solved with is read from the Result
    — the node positions (which place the fixed nodes and bone ends), loads,
    rest lengths, E·A, bone radii, the contact set (``contact_bone``) and the
    strings' sampled paths (the oracle's warm starts) — and the structure
    (fixed nodes, planes, laws) from its model."""

    def __init__(self, result, b: int, levels=LEVELS):
        m = result.model
        if result.string_length is None:
            raise ValueError("NetworkCheck needs a Result of exact strings")
        if any(s == "cylinder" for s in m.bone_shapes):
            raise ValueError("NetworkCheck handles capsule and sphere bones only")
        nu = m.n_user_nodes
        self.model, self.n_user, self.levels = m, nu, levels
        self.x_kernel = np.array(result.positions[b][:nu], float)
        self.loads = np.array(result.loads[b][:nu], float)
        self.radii = np.asarray(result.radii(b), float)
        self.tension_kernel = np.asarray(result.tension[b], float)
        self.length_kernel = np.asarray(result.length[b], float)
        self.strings = [k for k, e in enumerate(m.elements) if e.kind == STRING]
        self.ends = {k: (int(m.paths[k][0]), int(m.paths[k][-1])) for k in self.strings}
        law, law_params = law_arrays(m.elements, range(m.n_elements))
        self.string_law = {}
        for k in self.strings:     # a named string's internal elements: rest split evenly
            mine = np.flatnonzero(m.owner == k)
            self.string_law[k] = (float(result.rest_length[b][mine].sum()),
                                  float(result.stiffness[b][mine[0]]), law[k], law_params[k])
        self.kernel_paths = {k: np.array(result.path(b, k), float) for k in self.strings}
        self.fixed = np.array(m.fixed[:nu], bool)
        for i, j in m.bone_nodes:  # the bones' end nodes are given
            self.fixed[[i, j]] = True
        self.plane = np.any(m.plane_normal[:nu] != 0, axis=1) & ~self.fixed
        contact = result.contact_bone[b]
        self.contact = {i: int(contact[i]) for i in range(nu)
                        if contact[i] >= 0 and not self.fixed[i]}
        self.tmax = float(max(self.tension_kernel[k] for k in self.strings))
        self._at_kernel = None   # `residual_check`'s ladders at the kernel's nodes

    # ---- strings and forces
    def capsules(self, x):
        """The bones as ``(p0, p1, radius)`` at node positions x."""
        return [(x[i], x[j], r) for (i, j), r in zip(self.model.bone_nodes, self.radii)]

    def _paths_at(self, x, levels=None, warm=True, only=None):
        """`fine_path` of every string (or of ``only``) at node positions x, each
        dict with its tension ``T`` (N) and ``dTdL`` (N/mm) added.  ``warm``:
        keep the finest polylines as the next call's starts."""
        caps = self.capsules(x)
        out = {}
        for k in self.strings if only is None else only:
            a, b = self.ends[k]
            res = fine_path(x[a], x[b], caps, start=self._start[k], levels=levels or self.levels,
                            return_points=True)
            if warm:
                self._start[k] = res["points"]
            rest, ea, law, law_params = self.string_law[k]
            T, dT = element_tension_and_stiffness(res["L"], rest, ea, True, law, law_params)
            res["T"], res["dTdL"] = float(T), float(dT)
            out[k] = res
        return out

    def _node_forces(self, paths):
        """(n_user, 3) N: loads plus every string's pull T × its end tangents."""
        f = self.loads.copy()
        for k, res in paths.items():
            a, b = self.ends[k]
            f[a] += res["T"] * res["ta"]
            f[b] += res["T"] * res["tb"]
        return f

    def _plane_normal(self, i):
        n = self.model.plane_normal[i]
        return n / np.linalg.norm(n)

    def _contact_surface(self, i, y, x):
        """(outward normal, closest axis point, radius) of point y against the
        bone contact node i is held on, the bone placed by positions x."""
        c = self.contact[i]
        (ia, ib), r = self.model.bone_nodes[c], self.radii[c]
        _, normal, _, _, foot = _capsule_eval(y[None], x[ia], x[ib], r)
        return normal[0], foot[0], r

    def _unbalanced(self, x, f):
        """|force| (N) left on each free node once its plane and, where it presses
        in, its bone take their normal parts; and ``pull``: {contact node:
        outward normal force (N)} where the net force pulls a node off its bone
        (the bone cannot hold it — the contact set would change)."""
        out = np.zeros(self.n_user)
        pull = {}
        for i in np.nonzero(~self.fixed)[0]:
            g = f[i].copy()
            normals = [self._plane_normal(i)] if self.plane[i] else []
            if i in self.contact:
                n = self._contact_surface(i, x[i], x)[0]
                if g @ n < 0:
                    normals.append(n)
                else:
                    pull[int(i)] = float(g @ n)
            if normals:
                Q, _ = np.linalg.qr(np.array(normals).T)
                g = g - Q @ (Q.T @ g)
            out[i] = np.linalg.norm(g)
        return out, pull

    def _summary(self, paths):
        """Oracle errors over the strings: the largest ``L_err`` (mm), and over
        the taut ones ``t_err`` and ``T_err`` (dT/dL × L_err / Tmax)."""
        taut = [k for k in self.strings if paths[k]["T"] > 0]
        return dict(L_err=max(paths[k]["L_err"] for k in self.strings),
                    t_err=max((paths[k]["t_err"] for k in taut), default=0.0),
                    T_err=max((paths[k]["dTdL"] * paths[k]["L_err"] for k in taut),
                              default=0.0) / self.tmax)

    # ---- (1) the kernel's nodes under the oracle's strings
    def residual_check(self) -> dict:
        """The oracle's strings at the kernel's node positions.  Returns a dict:
        ``tmax`` (N, the kernel's largest string tension; the scale of every
        relative value), ``dT`` (largest |T_oracle − T_kernel| / tmax) and
        ``dT_worst`` (its string), ``dL`` (mm, largest |L_oracle − L_kernel|),
        ``residual`` (largest unbalanced force on a free node / tmax, see
        `_unbalanced`) and ``residual_node`` (its name), ``pull`` ({node index:
        N} contact nodes pulled off their bone), the oracle's own errors
        ``L_err`` (mm), ``t_err``, ``T_err`` (/ tmax), and ``seconds``."""
        t0 = time.perf_counter()
        self._start = {k: p.copy() for k, p in self.kernel_paths.items()}
        x = self.x_kernel
        paths = self._paths_at(x)
        # (`outer_solve` starts here: the same ladders, its warm starts after them)
        self._at_kernel = (x.copy(), paths, {k: p.copy() for k, p in self._start.items()})
        dT = {k: paths[k]["T"] - self.tension_kernel[k] for k in self.strings}
        worst = max(dT, key=lambda k: abs(dT[k]))
        res, pull = self._unbalanced(x, self._node_forces(paths))
        return dict(tmax=self.tmax, dT=float(abs(dT[worst])) / self.tmax,
                    dT_worst=self.model.element_names[worst],
                    dL=float(max(abs(paths[k]["L"] - self.length_kernel[k])
                                 for k in self.strings)),
                    residual=float(res.max()) / self.tmax,
                    residual_node=self.model.node_names[int(np.argmax(res))],
                    pull=pull, **self._summary(paths), seconds=time.perf_counter() - t0)

    # ---- (2) the free nodes solved again with the oracle's strings
    def _setup_dofs(self, x0):
        """Generalised coordinates: per free node a basis (3, nd) of the
        directions its plane and its bone leave free."""
        self._dofs = []
        for i in np.nonzero(~self.fixed)[0]:
            held = [self._plane_normal(i)] if self.plane[i] else []
            if i in self.contact:
                held.append(self._contact_surface(i, x0[i], x0)[0])
            basis = np.linalg.svd(np.array(held).T)[0][:, len(held):] if held else np.eye(3)
            self._dofs.append((int(i), basis))
        self._n_dofs = sum(B.shape[1] for _, B in self._dofs)

    def _place(self, i, y, x):
        """Point y put back on node i's plane and onto its bone's surface."""
        if self.plane[i]:
            n = self._plane_normal(i)
            y = y - ((y - self.model.plane_point[i]) @ n) * n
        if i in self.contact:
            normal, foot, r = self._contact_surface(i, y, x)
            y = foot + r * normal
        return y

    def _positions(self, z, x0):
        x = x0.copy()
        o = 0
        for i, B in self._dofs:
            x[i] = self._place(i, x0[i] + B @ z[o:o + B.shape[1]], x0)
            o += B.shape[1]
        return x

    def _generalised_residual(self, z, x0, f):
        """Jᵀ f per coordinate (N), J = ∂x/∂z by central differences of `_place`."""
        R = np.zeros(self._n_dofs)
        o, eps = 0, 1e-6
        for i, B in self._dofs:
            nd = B.shape[1]
            for q in range(nd):
                e = np.zeros(nd)
                e[q] = eps
                xp = self._place(i, x0[i] + B @ (z[o:o + nd] + e), x0)
                xm = self._place(i, x0[i] + B @ (z[o:o + nd] - e), x0)
                R[o + q] = ((xp - xm) / (2 * eps)) @ f[i]
            o += nd
        return R

    def _jacobian(self, z, x0, x):
        """∂R/∂z by forward differences at the coarsest level (only the strings
        a node ends moves), good enough for Newton's direction."""
        coarse = (self.levels[0],)
        base = self._paths_at(x, levels=coarse, warm=False)
        R0 = self._generalised_residual(z, x0, self._node_forces(base))
        J = np.zeros((self._n_dofs, self._n_dofs))
        o, eps = 0, 1e-5
        for i, B in self._dofs:
            touched = [k for k in self.strings if i in self.ends[k]]
            for q in range(B.shape[1]):
                zp = z.copy()
                zp[o + q] += eps
                xp = self._positions(zp, x0)
                paths = dict(base)
                paths.update(self._paths_at(xp, levels=coarse, warm=False, only=touched))
                J[:, o + q] = (self._generalised_residual(zp, x0, self._node_forces(paths))
                               - R0) / eps
            o += B.shape[1]
        return J

    def outer_solve(self, max_newton: int = 8, tol: float = 1e-9) -> dict:
        """Equilibrium of the free nodes with the oracle's strings, from the
        kernel's positions, the kernel's contact set held: Newton on the
        generalised residual until its largest entry ≤ ``tol`` × tmax (at most
        ``max_newton`` steps).  Returns a dict: ``dT`` (largest |T_oracle −
        T_kernel| / tmax) and ``dT_worst``, ``dx`` (mm, largest distance of a
        node from the kernel's) and ``dx_node``, ``residual`` (/ tmax, as in
        `residual_check`), ``newton`` (largest generalised residual / tmax per
        step), ``pull`` (as in `residual_check`), ``min_gap_free`` (mm,
        smallest gap of a free node to any bone: ≥ −1e-12 when no node went
        in), ``L_err``, ``T_err`` (as in `residual_check`), ``seconds``,
        ``T_oracle`` ({string name: N}) and ``x_oracle`` (n_user × 3 list, mm)."""
        t0 = time.perf_counter()
        self._start = {k: p.copy() for k, p in self.kernel_paths.items()}
        x0 = self.x_kernel.copy()
        self._setup_dofs(x0)
        z = np.zeros(self._n_dofs)
        history, J = [], None
        converged = False
        for step in range(max_newton):
            x = self._positions(z, x0)
            done = self._at_kernel
            # (`residual_check` solved these already: its nodes are the kernel's,
            # placed here again to within ~1e-15 mm)
            if step == 0 and done is not None and np.allclose(x, done[0], rtol=0.0, atol=1e-12):
                paths = done[1]
                self._start = {k: p.copy() for k, p in done[2].items()}
            else:
                paths = self._paths_at(x)
            R = self._generalised_residual(z, x0, self._node_forces(paths))
            history.append(float(np.abs(R).max(initial=0.0)) / self.tmax)
            if history[-1] < tol:
                converged = True
                break
            if J is None:
                J = self._jacobian(z, x0, x)
            z = z - np.linalg.lstsq(J, R, rcond=None)[0]
        if not converged:   # (the last step moved the nodes: their paths afresh)
            x = self._positions(z, x0)
            paths = self._paths_at(x)
        res, pull = self._unbalanced(x, self._node_forces(paths))
        caps = self.capsules(x)
        free = np.nonzero(~self.fixed)[0]
        min_gap = min((_capsule_eval(x[[i]], a, b, r)[0][0] for i in free for a, b, r in caps),
                      default=np.inf)
        dT = np.array([paths[k]["T"] - self.tension_kernel[k] for k in self.strings])
        dx = np.linalg.norm(x - self.x_kernel, axis=1)
        names = self.model.element_names
        summary = self._summary(paths)
        return dict(dT=float(np.abs(dT).max()) / self.tmax,
                    dT_worst=names[self.strings[int(np.argmax(np.abs(dT)))]],
                    dx=float(dx.max()), dx_node=self.model.node_names[int(np.argmax(dx))],
                    residual=float(res.max()) / self.tmax, newton=history, pull=pull,
                    min_gap_free=float(min_gap), L_err=summary["L_err"], T_err=summary["T_err"],
                    seconds=time.perf_counter() - t0,
                    T_oracle={names[k]: paths[k]["T"] for k in self.strings},
                    x_oracle=x.tolist())

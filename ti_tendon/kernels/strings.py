"""The exact strings' stages of the relaxation sweep (issue 19;
`ti_tendon.kernels.relax` composes them): every string one element, its path
the locally shortest curve over the bones (`ti_tendon.kernels.paths`), one
tension from its length, pulling its two end nodes along the path's tangents
(`string_path`); the wrapped pieces' pressure on their bones
(`bone_pressure`); and the residual of the paths' bridge points
(`path_residual`).  Units: mm, N."""
import taichi as ti

from .access import get3, set3
from .paths import crease_balance, crease_circle, shortest_path
from .physics import (STRING, bone_parameter, capsule_parameter, element_stiffness,
                      element_tension,
                      element_tension_and_stiffness, law_params_at, lever_weights, vec3)

# A wrapped string's straight end of length s, from its node to the tangent
# point, is stiff across it by T/s.  Along the bone's normal there (the node
# lifting off or pressing on) that is the length's own curvature, so it is
# floored only at NORMAL_FLOOR × the radius; sideways (the wrap rolling round
# the bone, whose lever is the wrap, not s) at the relaxation's `straight_floor`.
# Measured on the study's 132 distinct finger networks (exact strings, 20,000
# sweeps at most): one isotropic floor of 0.01 r left three crawling — a
# junction a hair above a bone, pulled back by T·sqrt(2δ/r), stepped with a
# stiffness several times too small; 0.001 r everywhere converged them but
# tripled the sweeps of the rest (median 151–249 → 569–1,245); this split
# (1e-5 r across the normal, with the exact strings' contact tolerance of
# `solvers.relaxation.CONTACT_EPS_EXACT`) converges all 132, median 154–260.
NORMAL_FLOOR = 1e-5


@ti.func
def _string_forces(y: ti.template(), b, k, e0, n_seg, strs: ti.template(), own: ti.template(),
                   law: ti.template(), law_params: ti.template(), bridge_x: ti.template(),
                   bridge_n: ti.template(), trial: ti.template(), stick: ti.template(),
                   pc_int: ti.template(), pc_n: ti.template(), pc_num: ti.template(),
                   pc_dir: ti.template(), path_res: ti.template(), tension: ti.template(),
                   fe: ti.template(), fe_end: ti.template(), ke: ti.template(),
                   ke_end: ti.template(), joints: ti.template(), bones: ti.template(),
                   bone_r: ti.template(), straight_floor, path_iter,
                   nonlinear_law: ti.template()):
    """String k (internal elements e0 … e0 + n_seg − 1) as one element: its path,
    length and tension T; T along the path's tangent on its first node (fe of
    e0) and on its last (fe_end of its last element), with the stiffness of
    the straight piece at each end, ``k' t tᵀ + T/ℓ (I − t tᵀ)`` (ℓ floored at
    ``straight_floor`` × the radius of a bone the piece wraps)."""
    na = strs[k, 2]
    nb = strs[k, 3]
    total, gmax, n = shortest_path(y, b, k, na, nb, path_iter, bridge_x, bridge_n, trial, stick,
                                   joints, bones, bone_r, pc_num, pc_int, pc_dir)
    pc_n[b, k] = n
    path_res[b, k] = gmax
    own[b, k, 2] = total
    k_axial = own[b, k, 1]
    t = 0.0
    dt = k_axial
    if ti.static(nonlinear_law):
        t, dt = element_tension_and_stiffness(total, own[b, k, 0], k_axial, True, law[e0],
                                              law_params_at(law_params, e0))
    else:
        t = element_tension(total, own[b, k, 0], k_axial, True)
    e_last = e0 + n_seg - 1
    for e in range(e0, e_last + 1):
        tension[b, e] = t
        set3(fe, b, e, vec3(0.0))
        set3(fe_end, b, e, vec3(0.0))
        for c in ti.static(range(6)):
            ke[b, e, c] = 0.0
            ke_end[b, e, c] = 0.0
    for end in ti.static(range(2)):
        j = 0 if end == 0 else n
        d = vec3(pc_dir[b, k, j, 3 * end], pc_dir[b, k, j, 3 * end + 1],
                 pc_dir[b, k, j, 3 * end + 2])
        ell = pc_num[b, k, j, 0]
        c = pc_int[b, k, j, 0]
        if c >= 0:
            ell = ti.max(pc_num[b, k, j, 2 + end], straight_floor * bone_r[b, c])
        kb = element_stiffness(d, ell, t, dt, t <= 0.0, 1.0, True)
        if c >= 0 and t > 0.0:
            kb += _normal_stiffness(y, b, ti.select(end == 0, na, nb), d, pc_num[b, k, j, 2 + end],
                                    ell, t, bones, bone_r, c)
        if end == 0:
            set3(fe, b, e0, t * d)
            for m in ti.static(range(6)):
                ke[b, e0, m] = kb[m]
        else:
            set3(fe_end, b, e_last, t * d)
            for m in ti.static(range(6)):
                ke_end[b, e_last, m] = kb[m]



@ti.func
def _normal_stiffness(y: ti.template(), b, node, d, straight, ell, t, bones: ti.template(),
                      bone_r: ti.template(), c):
    """The packed stiffness a wrapped end adds along bone c's normal at its
    tangent point, T/s − T/ℓ with s the straight end floored at `NORMAL_FLOOR`
    × r and ℓ the sideways length (see `NORMAL_FLOOR`)."""
    a = get3(y, b, bones[c, 0])
    e = get3(y, b, bones[c, 1])
    touch = get3(y, b, node) + straight * d
    nrm = touch - (a + bone_parameter(touch, a, e, bones[c, 2]) * (e - a))
    nrm -= nrm.dot(d) * d
    extra = 0.0
    if nrm.norm() > 0.0:
        nrm = nrm.normalized()
        extra = t / ti.max(straight, NORMAL_FLOOR * bone_r[b, c]) - t / ell
    return ti.max(extra, 0.0) * ti.Vector([nrm[0] * nrm[0], nrm[1] * nrm[1], nrm[2] * nrm[2],
                                           nrm[0] * nrm[1], nrm[0] * nrm[2], nrm[1] * nrm[2]])


@ti.func
def string_path(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b, k,
                straight_floor, path_iter, nonlinear_law: ti.template()):
    """String k of network b one element (if it is a string): its shortest path
    (kernels/paths.py), one tension from its length, pulling its two end nodes
    along the path's tangents there (the length's gradient)."""
    e0 = m.strs[k, 0]
    if m.kind[e0] == STRING:
        _string_forces(w.y, b, k, e0, m.strs[k, 1], m.strs, w.own, m.law,
                       m.law_params, s.bridge_x, s.bridge_n, w.trial, s.stick, w.pc_int,
                       w.pc_n, w.pc_num, w.pc_dir, w.path_res, w.tension, w.fe, w.fe_end,
                       w.ke, w.ke_end, m.joints, m.bones, p.bone_r, straight_floor, path_iter,
                       nonlinear_law)


@ti.func
def bone_pressure(m: ti.template(), w: ti.template(), b):
    """Each exact string's wrapped piece presses its bone: −T (dir_p + dir_q), to
    the bone's end nodes by the lever rule."""
    for k in range(m.strs.shape[0]):
        e0 = m.strs[k, 0]
        if m.kind[e0] == STRING:
            for j in range(w.pc_n[b, k] + 1):
                c = w.pc_int[b, k, j, 0]
                if c >= 0:
                    push = w.tension[b, e0] * vec3(
                        w.pc_dir[b, k, j, 0] + w.pc_dir[b, k, j, 3],
                        w.pc_dir[b, k, j, 1] + w.pc_dir[b, k, j, 4],
                        w.pc_dir[b, k, j, 2] + w.pc_dir[b, k, j, 5])
                    lw = lever_weights(w.pc_num[b, k, j, 1])
                    ia = m.bones[c, 0]
                    ib = m.bones[c, 1]
                    set3(w.force, b, ia, get3(w.force, b, ia) - lw[0] * push)
                    set3(w.force, b, ib, get3(w.force, b, ib) - lw[1] * push)


@ti.func
def crease_pressure(m: ti.template(), p: ti.template(), s: ti.template(), w: ti.template(), b):
    """Each exact string's bridge point held on a crease presses the two bones
    there with T (d₁ + d₂) (d₁, d₂ the directions its pieces leave it in): on
    each bone its part along that bone's normal (`crease_balance`), to the
    bone's end nodes by the lever rule.  (The wrapped pieces' own pressure,
    `bone_pressure`, ends at the point: a free point is balanced, d₁ + d₂ = 0.)"""
    for k in range(m.strs.shape[0]):
        e0 = m.strs[k, 0]
        if m.kind[e0] == STRING:
            for j in range(1, w.pc_n[b, k] + 1):
                cr = s.stick[b, k, j, 2]
                ok, J, O, u, r, R = crease_circle(w.y, b, cr, m.joints, m.bones, p.bone_r)
                if ok:
                    X = vec3(s.bridge_x[b, k, j - 1, 0], s.bridge_x[b, k, j - 1, 1],
                             s.bridge_x[b, k, j - 1, 2])
                    d1 = vec3(w.pc_dir[b, k, j - 1, 3], w.pc_dir[b, k, j - 1, 4],
                              w.pc_dir[b, k, j - 1, 5])
                    d2 = vec3(w.pc_dir[b, k, j, 0], w.pc_dir[b, k, j, 1], w.pc_dir[b, k, j, 2])
                    slope, c_big, c_small = crease_balance(X, J, O, u, r, R, d1, d2)
                    big = ti.select(p.bone_r[b, m.joints[cr, 0]] > p.bone_r[b, m.joints[cr, 1]],
                                    m.joints[cr, 0], m.joints[cr, 1])
                    for side in ti.static(range(2)):
                        c = big if side == 0 else m.joints[cr, 0] + m.joints[cr, 1] - big
                        push = w.tension[b, e0] * ((c_big / R) * (X - J) if side == 0
                                                   else (c_small / r) * (X - O))
                        ia = m.bones[c, 0]
                        ib = m.bones[c, 1]
                        lw = lever_weights(capsule_parameter(X, get3(w.y, b, ia), get3(w.y, b, ib)))
                        set3(w.force, b, ia, get3(w.force, b, ia) + lw[0] * push)
                        set3(w.force, b, ib, get3(w.force, b, ib) + lw[1] * push)


@ti.func
def path_residual(m: ti.template(), w: ti.template(), b, res):
    """The residual with each exact string's bridge points: a point off its
    shortest path is a massless point with the unbalanced force T |∇L|."""
    for k in range(m.strs.shape[0]):
        if m.kind[m.strs[k, 0]] == STRING:
            res = ti.max(res, w.tension[b, m.strs[k, 0]] * w.path_res[b, k])
    return res

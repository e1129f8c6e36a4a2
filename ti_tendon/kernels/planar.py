"""The specialised relaxation kernel: planar networks, topology fixed at compile time.

Same algorithm as `ti_tendon.kernels.relax` (Nesterov over block Jacobi with
gradient restart, the same step factor, caps, stiffness floor and stopping
rule, so the same sweeps and answers equal to rounding), for networks whose
nodes all lie in z = 0 with in-plane loads and no bones, planes or particles:

* 2 degrees of freedom per node (2×2 blocks, `solve_sym2`);
* the structure — element ends and kinds, fixed nodes, each node's incident
  elements — is baked in with ``ti.static``: loops over elements and nodes
  unroll and every index is a constant, so there are no indirect loads and no
  branches on element kinds or fixed flags.

`planar_kernel(structure)` builds one kernel per structure; the solver keeps
them per process, and Taichi's offline cache keeps the compiled code across
processes (the first compile of a 25-node, 72-link lattice takes a few seconds).
"""
import taichi as ti

from .node import capped, capped_step2, converged, momentum_count, nesterov_beta
from .physics import XX, XY, YY, element_stiffness, element_tension, vec2, vec3


def planar_kernel(n_nodes: int, ends: tuple, is_string: tuple, fixed: tuple,
                  incidence: tuple):
    """A relaxation kernel for one planar structure.

    ``ends``: ((a, b), ...) node indices per element; ``is_string``: per element;
    ``fixed``: per node; ``incidence``: per node, ((element, sign), ...) with
    sign +1 where the node is the element's first end.
    """
    n_elem = len(ends)

    @ti.kernel
    def relax_planar(x: ti.types.ndarray(), v: ti.types.ndarray(), kcount: ti.types.ndarray(),
                     load: ti.types.ndarray(), rest: ti.types.ndarray(),
                     k_axial: ti.types.ndarray(), k_floor: ti.types.ndarray(),
                     step_cap: ti.types.ndarray(), tol: ti.types.ndarray(),
                     iters: ti.types.ndarray(), residual: ti.types.ndarray(),
                     done: ti.types.ndarray(), y: ti.types.ndarray(), fe: ti.types.ndarray(),
                     ke: ti.types.ndarray(), tension: ti.types.ndarray(),
                     force: ti.types.ndarray(), max_iter: ti.i32, alpha: float,
                     beta_max: float, momentum: ti.i32, grain: ti.template()):
        n_net = x.shape[0]
        for slot in range(n_net * grain):
            b = slot // grain
            if slot % grain == 0 and done[b] == 0:
                k_count = kcount[b]
                n_iter = iters[b]
                tol_b = tol[b]
                for it in range(max_iter + 1):
                    beta = 0.0
                    if momentum != 0:
                        beta = nesterov_beta(k_count, beta_max)
                    # ---- extrapolate to y (momentum capped like the step) ----
                    for i in ti.static(range(n_nodes)):
                        p = vec2(x[b, i, 0], x[b, i, 1])
                        if ti.static(not fixed[i]):
                            p += capped(beta * vec2(v[b, i, 0], v[b, i, 1]), step_cap[i])
                        y[b, i, 0] = p[0]
                        y[b, i, 1] = p[1]
                    # ---- element pass -----------------------------------------
                    for e in ti.static(range(n_elem)):
                        ia, ib = ti.static(ends[e])
                        d = vec2(y[b, ib, 0] - y[b, ia, 0], y[b, ib, 1] - y[b, ia, 1])
                        length = ti.max(d.norm(), 1e-30)
                        n = d / length
                        k = k_axial[b, e]
                        t = element_tension(length, rest[b, e], k, ti.static(is_string[e]))
                        tension[b, e] = t
                        fe[b, e, 0] = t * n[0]
                        fe[b, e, 1] = t * n[1]
                        # slack strings keep k n nᵀ (slack_scale 1), as in kernels/relax.py
                        kb = element_stiffness(vec3(n[0], n[1], 0.0), length, t, k, t <= 0.0,
                                               1.0, True)
                        ke[b, e, 0] = kb[XX]
                        ke[b, e, 1] = kb[YY]
                        ke[b, e, 2] = kb[XY]
                    # ---- node pass: gather, residual, block-Jacobi step ---------
                    res = 0.0
                    power = 0.0
                    for i in ti.static(range(n_nodes)):
                        f = vec2(load[b, i, 0], load[b, i, 1])
                        kxx = k_floor[b, i]
                        kyy = k_floor[b, i]
                        kxy = 0.0
                        for s in ti.static(incidence[i]):
                            e, sign = ti.static(s)
                            f += sign * vec2(fe[b, e, 0], fe[b, e, 1])
                            kxx += ke[b, e, 0]
                            kyy += ke[b, e, 1]
                            kxy += ke[b, e, 2]
                        force[b, i, 0] = f[0]
                        force[b, i, 1] = f[1]
                        if ti.static(not fixed[i]):
                            res = ti.max(res, f.dot(f))
                            p = (vec2(y[b, i, 0], y[b, i, 1])
                                 + alpha * capped_step2(kxx, kyy, kxy, f, step_cap[i]))
                            vi = p - vec2(x[b, i, 0], x[b, i, 1])
                            power += f.dot(vi)
                            v[b, i, 0] = vi[0]
                            v[b, i, 1] = vi[1]
                            x[b, i, 0] = p[0]
                            x[b, i, 1] = p[1]
                    res = ti.sqrt(res)
                    if converged(res, tol_b) or it == max_iter:
                        # stop at y, where the residual was measured (undo the step)
                        residual[b] = res
                        if converged(res, tol_b):
                            done[b] = 1
                            k_count = 0
                        kcount[b] = k_count
                        iters[b] = n_iter
                        for i in ti.static(range(n_nodes)):
                            if ti.static(not fixed[i]):
                                for c in ti.static(range(2)):
                                    if res <= tol_b:
                                        v[b, i, c] = 0.0
                                    else:
                                        v[b, i, c] = v[b, i, c] - (x[b, i, c] - y[b, i, c])
                                    x[b, i, c] = y[b, i, c]
                        break
                    k_count = momentum_count(k_count, power)
                    n_iter += 1

    return relax_planar

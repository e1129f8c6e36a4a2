"""Write your own Taichi relaxation from ti-tendon's building blocks.

A small 3-D net (a hub and a second junction below it, hung from four anchors)
is relaxed by the kernel below — plain damped block Jacobi, written with
`ti_tendon.kernels`' element law, stiffness, capped step and convergence test —
and the answer is checked against `ti_tendon.solve` on the same network.

    python examples/custom_kernel.py
"""
import os
import sys

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import numpy as np
import taichi as ti

import ti_tendon as tt
from ti_tendon import kernels as tk
from ti_tendon import runtime

vec3 = ti.math.vec3


@ti.kernel
def relax_net(x: ti.types.ndarray(dtype=vec3, ndim=1), load: ti.types.ndarray(dtype=vec3, ndim=1),
              fixed: ti.types.ndarray(), ends: ti.types.ndarray(), rest: ti.types.ndarray(),
              k_axial: ti.types.ndarray(), force: ti.types.ndarray(dtype=vec3, ndim=1),
              stiff: ti.types.ndarray(dtype=ti.types.vector(6, ti.f64), ndim=1),
              tol: ti.f64, cap: ti.f64, max_iter: ti.i32) -> ti.i32:
    """Sweeps to equilibrium (-1 if max_iter is reached); one network, one thread."""
    done = -1
    ti.loop_config(serialize=True)
    for _ in range(1):
        for it in range(max_iter):
            for i in range(x.shape[0]):          # gather: loads, then every element
                force[i] = load[i]
                stiff[i] = ti.Vector([0.0] * 6, ti.f64)
            for e in range(ends.shape[0]):
                a, b = ends[e, 0], ends[e, 1]
                d = x[b] - x[a]
                length = d.norm()
                n = d / length
                t, dt = tk.element_tension_and_stiffness(length, rest[e], k_axial[e], True,
                                                         tk.LINEAR, ti.math.vec2(0.0))
                kb = tk.element_stiffness(n, length, t, dt, t <= 0.0, 1.0, True)
                force[a] += t * n
                force[b] -= t * n
                stiff[a] += kb
                stiff[b] += kb
            res = 0.0
            for i in range(x.shape[0]):
                if fixed[i] == 0:
                    res = ti.max(res, force[i].norm())
            if tk.converged(res, tol):
                done = it
                break
            for i in range(x.shape[0]):            # damped block-Jacobi step
                if fixed[i] == 0:
                    x[i] += 0.5 * tk.capped_step(tk.unpack_sym3(stiff[i]), force[i], cap)
    return done


def build():
    b = tt.ModelBuilder("custom net")
    for k, (px, py) in enumerate([(-40, -40), (40, -40), (40, 40), (-40, 40)]):
        b.add_node(f"anchor{k}", [px, py, 0.0], fixed=True)
    b.add_node("hub", [0.0, 0.0, -20.0])
    b.add_node("low", [10.0, 5.0, -45.0])
    for k in range(4):
        b.add_string(f"s{k}", f"anchor{k}", "hub", modulus=1000.0, radius=0.4,
                     rest_length=48.0 + 2.0 * k)
    b.add_string("drop", "hub", "low", modulus=1000.0, radius=0.4, rest_length=24.0)
    b.add_string("side", "anchor1", "low", modulus=600.0, radius=0.4, rest_length=70.0)
    b.add_load("hub", [0.0, 0.0, -10.0])
    b.add_load("low", [3.0, 0.0, -6.0])
    return b.finalize()


def main() -> int:
    runtime.ensure("cpu", "f64")
    model = build()
    x = model.positions.copy()
    load = model.loads.copy()
    peak = np.linalg.norm(load, axis=1).max()
    force = np.zeros_like(x)
    stiff = np.zeros((model.n_nodes, 6))
    sweeps = relax_net(x, load, model.fixed.astype(np.int32), model.ends.astype(np.int32),
                       model.rest_length.copy(), model.stiffness / model.rest_length, force,
                       stiff, 1e-9 * peak, 2.0, 200_000)
    ref = tt.solve(model, tol=1e-9)
    diff = np.abs(x - ref.positions[0]).max()
    print(f"custom kernel: {sweeps} sweeps of plain damped block Jacobi")
    print(f"ti_tendon.solve ({ref.method}): {ref.iterations[0]} iterations")
    print(f"checked: largest difference in node positions {diff:.2e} mm (limit 1e-6 mm)")
    reaction = -force[model.fixed].sum(axis=0)
    balance = np.abs(reaction + load.sum(axis=0)).max()
    print(f"checked: Σ reactions + Σ loads = {balance:.2e} N (limit 1e-6 N)")
    ok = sweeps >= 0 and diff <= 1e-6 and balance <= 1e-6
    print("OK" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

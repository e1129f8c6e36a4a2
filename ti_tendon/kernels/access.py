"""Small vectors of the kernels' batched arrays: a node's 3-vector ``a[b, i, :]``
of network b (`get3`, `set3`), a per-node model 3-vector ``a[i, :]`` (`get3s`),
and a packed symmetric 3×3 block ``a[b, i, :6]`` (`get6`)."""
import taichi as ti


@ti.func
def get3(a: ti.template(), b, i):
    return ti.Vector([a[b, i, 0], a[b, i, 1], a[b, i, 2]])


@ti.func
def set3(a: ti.template(), b, i, v):
    a[b, i, 0] = v[0]
    a[b, i, 1] = v[1]
    a[b, i, 2] = v[2]


@ti.func
def get3s(a: ti.template(), i):
    return ti.Vector([a[i, 0], a[i, 1], a[i, 2]])


@ti.func
def get6(a: ti.template(), b, i):
    return ti.Vector([a[b, i, 0], a[b, i, 1], a[b, i, 2], a[b, i, 3], a[b, i, 4], a[b, i, 5]])

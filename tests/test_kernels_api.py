"""The public kernel API: every name in ti_tendon.kernels.__all__ importable and
documented, the node-pass building blocks against their contracts, and every
example runs and checks itself."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import taichi as ti

import ti_tendon.kernels as tk
from ti_tendon import runtime

ROOT = Path(__file__).resolve().parents[1]


def test_public_names_are_importable_and_documented():
    assert len(tk.__all__) == len(set(tk.__all__))
    for name in tk.__all__:
        obj = getattr(tk, name)
        if callable(obj):
            doc = getattr(obj, "__doc__", None) or getattr(getattr(obj, "func", None),
                                                           "__doc__", None)
            assert doc and doc.strip(), f"{name} has no docstring"
            assert name in tk.__doc__, f"{name} missing from the module's overview"


@ti.kernel
def _node_blocks(K: ti.types.ndarray(), r: ti.types.ndarray(), n: ti.types.ndarray(),
                 cap: ti.types.ndarray(), step: ti.types.ndarray(), plane: ti.types.ndarray(),
                 tang: ti.types.ndarray()):
    for i in range(K.shape[0]):
        M = tk.unpack_sym3(ti.Vector([K[i, c] for c in ti.static(range(6))], dt=float))
        ri = ti.Vector([r[i, 0], r[i, 1], r[i, 2]])
        ni = ti.Vector([n[i, 0], n[i, 1], n[i, 2]])
        s = tk.capped_step(M, ri, cap[i])
        Kp = tk.restrict_to_plane(M, ni, M.trace())
        sp = tk.solve_sym3(Kp, tk.tangential(ri, ni))
        t = tk.tangential(ri, ni)
        for c in ti.static(range(3)):
            step[i, c] = s[c]
            plane[i, c] = sp[c]
            tang[i, c] = t[c]


def test_node_blocks_meet_their_contracts():
    runtime.ensure()
    rng = np.random.default_rng(0)
    m = 300
    A = rng.normal(size=(m, 3, 3))
    K = A @ A.transpose(0, 2, 1) + np.eye(3)
    r = rng.normal(size=(m, 3)) * 5
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cap = rng.uniform(0.1, 3.0, m)
    packed = np.stack([K[:, 0, 0], K[:, 1, 1], K[:, 2, 2], K[:, 0, 1], K[:, 0, 2], K[:, 1, 2]],
                      axis=1)
    step, plane, tang = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros((m, 3))
    _node_blocks(packed, r, n, cap, step, plane, tang)
    free = np.linalg.solve(K, r[..., None])[..., 0]
    long = np.linalg.norm(free, axis=1) > cap
    assert long.any() and (~long).any()
    assert np.allclose(step[~long], free[~long])
    assert np.allclose(np.linalg.norm(step[long], axis=1), cap[long])
    assert np.allclose(np.cross(step[long], free[long]), 0, atol=1e-9)     # same direction
    # the tangential force has no normal part; the restricted step stays in the plane
    # and balances the tangential force with the tangential stiffness
    assert np.allclose(np.sum(tang * n, axis=1), 0, atol=1e-12)
    assert np.allclose(np.sum(plane * n, axis=1), 0, atol=1e-9)
    P = np.eye(3) - n[:, :, None] * n[:, None, :]
    assert np.allclose(np.einsum("bij,bjk,bk->bi", P, K, plane), tang, atol=1e-9)


@ti.func
def _v(arr: ti.template(), i):
    return ti.Vector([arr[i, 0], arr[i, 1], arr[i, 2]])


@ti.kernel
def _contact_blocks(p: ti.types.ndarray(), a0: ti.types.ndarray(), b0: ti.types.ndarray(),
                    a1: ti.types.ndarray(), b1: ti.types.ndarray(), r: ti.types.ndarray(),
                    f: ti.types.ndarray(), gap: ti.types.ndarray(), crease: ti.types.ndarray(),
                    lam: ti.types.ndarray()):
    for i in range(p.shape[0]):
        t, n, dist = tk.capsule_gap(_v(p, i), _v(a0, i), _v(b0, i), r[i, 0])
        gap[i, 0] = t
        gap[i, 1] = dist
        for c in ti.static(range(3)):
            gap[i, 2 + c] = n[c]
        q = tk.onto_crease(_v(p, i), _v(a0, i), _v(b0, i), r[i, 0], _v(a1, i), _v(b1, i),
                           r[i, 1])
        for c in ti.static(range(3)):
            crease[i, c] = q[c]
        t0, m0, d0 = tk.capsule_gap(q, _v(a0, i), _v(b0, i), r[i, 0])
        t1, m1, d1 = tk.capsule_gap(q, _v(a1, i), _v(b1, i), r[i, 1])
        l0, l1 = tk.contact_forces(_v(f, i), m0, m1, True)
        lam[i, 0] = l0
        lam[i, 1] = l1


def test_contact_blocks_meet_their_contracts():
    """The capsule gap against the NumPy capsule geometry; the crease point on
    both surfaces; the contact forces against SciPy's NNLS."""
    from scipy.optimize import nnls

    from ti_tendon import physics
    runtime.ensure()
    rng = np.random.default_rng(5)
    m = 200
    a0 = rng.normal(size=(m, 3)) * 5
    b0 = a0 + np.array([40.0, 0, 0]) + rng.normal(size=(m, 3))
    a1 = b0.copy()                                # two capsules meeting at a joint
    b1 = a1 + np.array([25.0, -25.0, 0]) + rng.normal(size=(m, 3))
    r = np.stack([rng.uniform(6, 9, m), rng.uniform(4, 6, m)], axis=1)
    p = b0 + np.array([0.0, -3.0, 0.0]) + rng.normal(size=(m, 3))   # near the inside of the joint
    f = rng.normal(size=(m, 3)) * 5
    gap, crease, lam = np.zeros((m, 5)), np.zeros((m, 3)), np.zeros((m, 2))
    _contact_blocks(p, a0, b0, a1, b1, r, f, gap, crease, lam)
    s, n, dist = physics.capsule_surface_point(p, a0, b0, r[:, 0])
    assert np.allclose(gap[:, 0], physics.capsule_parameter(p, a0, b0))
    assert np.allclose(gap[:, 1], dist) and np.allclose(gap[:, 2:], n)
    # the crease point lies on both surfaces (where the normals are not parallel)
    for a, b, k in ((a0, b0, 0), (a1, b1, 1)):
        _, _, d = physics.capsule_surface_point(crease, a, b, r[:, k])
        assert np.allclose(d, r[:, k], atol=1e-9)
    # the contact forces: SciPy's NNLS of min |f + N λ|, λ ≥ 0
    for i in range(m):
        _, m0, _ = physics.capsule_surface_point(crease[i], a0[i], b0[i], r[i, 0])
        _, m1, _ = physics.capsule_surface_point(crease[i], a1[i], b1[i], r[i, 1])
        want, _ = nnls(np.stack([m0, m1], axis=1), -f[i])
        assert np.allclose(lam[i], want, atol=1e-9)


def _run(script, *args, cwd=None):
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    return subprocess.run([sys.executable, str(ROOT / "examples" / script), *args],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=600)


@pytest.mark.parametrize("script, args", [
    ("custom_kernel.py", []),
    ("batch_random.py", ["--n", "300", "--out", "{tmp}/fan.png"]),
    ("toe_finger.py", ["--posture", "extended"]),
])
def test_examples_run_and_check_themselves(tmp_path, script, args):
    proc = _run(script, *[a.format(tmp=tmp_path) for a in args], cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.strip().endswith("OK")
    assert "checked:" in proc.stdout
    if script == "batch_random.py":
        assert (tmp_path / "fan.png").stat().st_size > 10_000


def test_a_kernel_launched_before_init_raises_one_clear_line(tmp_path):
    """A user's kernel launched before any start-up: our NotInitialisedError (one
    line naming ti_tendon.kernels.init), not Taichi's AttributeError; after
    tk.init the same kernel runs, with the flags given by keyword."""
    code = r'''
import taichi as ti
import ti_tendon.kernels as tk
from ti_tendon.errors import InputError

@ti.kernel
def tension(length: ti.f64) -> ti.f64:
    t, dt = tk.element_tension_and_stiffness(length=length, rest_length=10.0, k_axial=2.0,
                                             is_string=True, law=tk.LINEAR,
                                             params=ti.math.vec2(0.0, 0.0))
    kb = tk.element_stiffness(n=ti.math.vec3(1.0, 0.0, 0.0), length=length, tension=t,
                              k_axial=dt, is_slack=t <= 0.0, slack_scale=1.0,
                              positive_geometric=True)
    return t + 1000.0 * kb[0]

try:
    tension(12.0)
except tk.NotInitialisedError as err:
    assert isinstance(err, InputError) and "\n" not in str(err), str(err)
    print("ERROR", err)
tk.init(arch="cpu", precision="f64")
print("VALUE", tension(12.0))
'''
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    script = tmp_path / "mine.py"        # Taichi reads a kernel's source from its file
    script.write_text(code)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env=env, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    errors = [ln for ln in lines if ln.startswith("ERROR ")]
    assert len(errors) == 1 and "ti_tendon.kernels.init" in errors[0], proc.stdout
    assert "AttributeError" not in proc.stderr
    value = float([ln for ln in lines if ln.startswith("VALUE ")][0].split()[1])
    # T = 2 N/mm × 2 mm = 4 N; packed XX = k = 2 N/mm → 4 + 1000·2
    assert value == pytest.approx(4.0 + 2000.0)


@ti.kernel
def _misspelt() -> ti.f64:
    y = 1.0
    return y + not_a_name_anywhere  # noqa: F821


def test_a_kernel_error_still_names_its_file_line_and_code():
    """Taichi's front end labels statements with file, line and code only
    (`runtime._quick_front_end`, a compile-time saving): an error in a
    kernel still says where it is."""
    runtime.ensure()
    with pytest.raises(Exception) as err:
        _misspelt()
    text = str(err.value)
    assert f'File "{Path(__file__).resolve()}"' in text or "test_kernels_api.py" in text
    line = next(i for i, s in enumerate(Path(__file__).read_text().splitlines(), 1)
                if "not_a_name_anywhere  #" in s)
    assert f"line {line}" in text
    assert "return y + not_a_name_anywhere" in text
    assert "not_a_name_anywhere" in text.splitlines()[-1]


def test_kernels_in_a_class_still_take_self():
    """Taichi's decorators ask whether they stand in a class body by the
    caller's source line (`runtime.quick_decorators`, an import-time saving):
    a ``ti.kernel`` method of a ``ti.data_oriented`` class still binds its
    object, and a module-level one does not."""
    from taichi.lang import kernel_impl

    runtime.ensure()
    assert getattr(kernel_impl._inside_class, "_ti_tendon_quick", False)

    @ti.data_oriented
    class Scaled:
        def __init__(self, factor):
            self.factor = factor

        @ti.kernel
        def fill(self, out: ti.types.ndarray()):
            for i in range(out.shape[0]):
                out[i] = self.factor * i

    out = np.zeros(4)
    Scaled(2.5).fill(out)
    np.testing.assert_array_equal(out, [0.0, 2.5, 5.0, 7.5])

    @ti.kernel
    def plain(out: ti.types.ndarray()):
        for i in range(out.shape[0]):
            out[i] = 1.0

    plain(out)
    np.testing.assert_array_equal(out, 1.0)

"""The toe-region tendon law: closed form on one string, the SciPy energy oracle
on random networks, with both solvers; files and results carry it."""
import dataclasses

import numpy as np
import pytest

import ti_tendon as tt
from ti_tendon import physics
from ti_tendon.builder import ModelBuilder
from ti_tendon.reference import solve_reference
from ti_tendon.model import law_arrays

EA = 1000.0 * np.pi * 0.25      # N (E = 1000 MPa, r = 0.5 mm)
L0 = 50.0


def _hanging(force):
    b = ModelBuilder("toe string")
    b.add_node("anchor", [0, 0], fixed=True)
    b.add_node("end", [0, -L0])
    b.add_string("s", "anchor", "end", modulus=1000.0, radius=0.5, rest_length=L0, law="toe")
    b.add_load("end", [0, -force])
    return b.finalize()


def _closed_form_strain(force, et=physics.TOE_STRAIN, k=physics.TOE_SHAPE):
    """Inverse of the toe law: the strain at which the string carries ``force``."""
    t_et = EA * et * (1 - np.exp(-k)) / k
    if force <= t_et:
        return et / k * np.log1p(force * k * np.exp(k) / (EA * et))
    return et + (force - t_et) / EA


@pytest.mark.parametrize("force", [2.0, 20.0])      # inside the toe region, and past it
@pytest.mark.parametrize("method", ["relax", "newton"])
def test_single_string_against_closed_form(force, method):
    m = _hanging(force)
    r = tt.solve(m, method=method, tol=1e-10)
    assert r.converged[0]
    strain = _closed_form_strain(force)
    assert r.tension[0, 0] == pytest.approx(force, rel=1e-8)
    assert r.strain[0, 0] == pytest.approx(strain, rel=1e-7)
    assert r.positions[0, 1, 1] == pytest.approx(-L0 * (1 + strain), abs=1e-6)
    lin = tt.solve(_hanging(force).with_rest_lengths([L0]), method=method)   # same model
    assert lin.strain[0, 0] == pytest.approx(strain, rel=1e-6)
    d = r.to_dict(0)["strings"]["s"]
    assert d["law"] == "toe" and d["strain"] == pytest.approx(strain, rel=1e-7)
    # more compliant than the linear law under the same load
    assert strain > force / EA


def _toe_network(seed, dim):
    from conftest import random_network
    m = random_network(seed, dim=dim)
    toe = np.where(m.kind == physics.STRING, 0.03, 0.0)
    toe[::3] = 0.0                       # a mix of laws
    elements = tuple(dataclasses.replace(e, law="toe" if toe[k] else "linear",
                                         law_params=(float(toe[k]), physics.TOE_SHAPE)
                                         if toe[k] else ())
                     for k, e in enumerate(m.elements))
    kinds, params = law_arrays(elements, m.owner)
    return dataclasses.replace(m, elements=elements, law=kinds, law_params=params)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_toe_networks_match_the_energy_oracle(dim, seed):
    m = _toe_network(seed, dim)
    assert m.nonlinear_law
    peak = np.linalg.norm(m.loads, axis=1).max()
    x_ref, _, res = solve_reference(m, tol=1e-9)
    assert res <= 1e-6 * peak             # trust-exact may stop a little short of 1e-9
    # convex energy: the oracle finds the same minimum from a perturbed start
    rng = np.random.default_rng(seed)
    start = m.positions + np.where(m.fixed[:, None], 0.0, rng.normal(0, 2.0, m.positions.shape))
    if dim == 2:
        start[:, 2] = 0.0
    x_ref2, _, res2 = solve_reference(m, tol=1e-9, start=start)
    assert res2 <= 1e-6 * peak and np.abs(x_ref2 - x_ref).max() < 1e-5
    for method in ("relax", "newton"):
        r = tt.solve(m, method=method, tol=1e-9)
        assert r.converged[0], method
        assert np.abs(r.positions[0] - x_ref).max() < 1e-5, method


def test_toe_law_in_model_files(tmp_path):
    m = _hanging(5.0)
    from ti_tendon.model_file import load_model, model_to_toml
    path = tmp_path / "toe.toml"
    path.write_text(model_to_toml(m))
    back = load_model(path)
    assert back.elements[0].law == "toe" and back.law_params[0, 0] == pytest.approx(0.03)
    assert back.elements[0].law_parameters == {"toe_strain": 0.03, "toe_shape": 3.0}
    bad = path.read_text().replace('law = "toe"', 'law = "spring"')
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(tt.ModelError, match="law"):
        load_model(tmp_path / "bad.toml")
    with pytest.raises(tt.ModelError, match="toe"):
        b = ModelBuilder()
        b.add_node("a", [0, 0], fixed=True)
        b.add_node("c", [1, 0])
        b.add_string("s", "a", "c", modulus=1, radius=1, toe_strain=0.02)   # linear law

"""Issue 23: the shared-tone form-finding rule (a linear programme) and the
transverse band's pre-strain.  Fast: a few drafts and one small solve."""
from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

from ti_tendon import finger, solve  # noqa: E402
from ti_tendon.model import STRING  # noqa: E402
from ti_tendon.studies import sensitivity_prestrain  # noqa: E402


def _draft(band, posture, topology="with_transverse"):
    v = finger.Variant(band, "tone", "schematic", "test")
    return finger.draft(v, "test", finger.POSTURES[posture], topology, "proximal",
                        finger.SCHEMATIC, 0.05, None, posture)


def _unbalanced(m, form):
    """Largest force left on a drawn free junction by a form_find result,
    recomputed from the drawn segment directions."""
    x = m.positions
    loads = finger.loads_for(m, finger.TONE)
    strings = [k for k, e in enumerate(m.elements) if e.kind == STRING]
    worst = 0.0
    for i in range(m.n_user_nodes):
        if m.fixed[i]:
            continue
        f = loads[i].copy()
        for k in strings:
            p = m.paths[k]
            for end, nxt in ((p[0], p[1]), (p[-1], p[-2])):
                if end == i:
                    u = x[nxt] - x[i]
                    f += form["tension"][k] * u / np.linalg.norm(u)
        name = m.node_names[i]
        if name in form["plane"]:
            f += form["plane"][name] * m.plane_normal[i]
        if name in form["contact"]:
            _, normal = finger.bone_gap(m, x[i], x)
            f += form["contact"][name] * normal
        worst = max(worst, float(np.linalg.norm(f)))
    return worst


@pytest.mark.parametrize("band,posture", [("c1_i", "flexed"), ("c2_l", "extended"),
                                          ("c2_l", "flexed")])
def test_shared_tone_balances_as_well_and_raises_the_smallest_tension(band, posture):
    m = _draft(band, posture)
    ln = finger.form_find(m)
    lp = finger.form_find(m, rule="shared")
    strings = [k for k, e in enumerate(m.elements) if e.kind == STRING]
    t_ln, t_lp = ln["tension"][strings], lp["tension"][strings]
    assert np.all(t_lp >= -1e-9)
    # the same balance (the least-squares optimum; exact where the drawing allows)
    assert lp["residual"] == pytest.approx(ln["residual"], abs=1e-6)
    assert _unbalanced(m, lp) == pytest.approx(lp["residual"], abs=1e-6)
    assert t_lp.min() >= t_ln.min() - 1e-9
    if band == "c1_i":          # unknowns outnumber equations: the LP shares the tone
        assert ln["residual"] < 1e-6
        assert t_lp.min() > t_ln.min() + 0.1


def test_rest_tone_shared_variant_builds():
    v = finger.VARIANTS["rest_tone_shared"]
    assert v.rest == "tone_shared" and v.rest in finger.REST_RULES and v.band == "c2_l"
    with pytest.raises(ValueError):
        finger.form_find(_draft("c2_l", "extended"), rule="nope")


def test_prestrained_band_between_fixed_ends_carries_ea_s():
    """The settled paper's-band network with every user node fixed: the band's
    ends cannot move, so a pre-strain s gives T = E·A·s, up to what the band's
    own particles give back by sliding over the bones."""
    m = finger.networks("transverse_c2_l", "with_transverse", ["extended"], ["proximal"])[0]
    fixed = m.fixed.copy()
    fixed[: m.n_user_nodes] = True
    held = dataclasses.replace(m, fixed=fixed)
    k = [held.element_names.index(n) for n in sensitivity_prestrain.BAND]
    for s in (0.002, 0.01):
        pm = sensitivity_prestrain.prestrained([held], s)[0]   # taut length, then / (1 + s)
        ea = np.array([pm.elements[j].modulus * pm.elements[j].area for j in k])
        assert ea == pytest.approx(np.pi * 0.25 * 1000.0)
        r = solve(pm, max_iter=20_000)
        assert bool(r.converged[0])
        t = r.tension[0, k]
        assert t == pytest.approx(ea * s, rel=0.05)

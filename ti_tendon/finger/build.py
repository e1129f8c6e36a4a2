"""The study's networks: every posture × insertion × geometry of one topology,
drafted on the finger (`network`) and given rest lengths by the variant's rule
(`form`: ``draped``, ``tone``, ``tone_shared`` or ``reference``)."""
from __future__ import annotations

import numpy as np

from ..model import Model
from .anatomy import (DEFAULT_VARIANT, INSERTIONS, LAYOUTS, POSTURES, REFERENCE_POSTURE,
                      REST_RULES, TOPOLOGIES, Geometry, get_variant)
from .form import form_found
from .network import draft, named_postures, posture_angles, remodel, with_loading


def networks(variant=DEFAULT_VARIANT, topology: str = "without_transverse",
             postures=("extended", "flexed"), insertions=INSERTIONS, geometries=(None,),
             lift: float = 0.05, memo=None) -> list:
    """Unloaded models of one structure for every geometry × insertion × posture
    (that order, postures as names or (name, (MCP, PIP, DIP)) pairs), with rest
    lengths and start positions by ``variant.rest``; form-found networks are
    settled in one batched solve.  Each model's ``extras['case']`` names its
    factors; `with_loading` loads it.  ``memo``: a dict shared by several calls
    (`form.form_found`: settlings already solved are not solved again)."""
    v = get_variant(variant)
    v_name = variant if isinstance(variant, str) else "custom"
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {', '.join(TOPOLOGIES)}, got {topology!r}")
    if v.rest not in REST_RULES:
        raise ValueError(f"rest must be one of {', '.join(REST_RULES)}, got {v.rest!r}")
    plist = named_postures(postures)
    geoms = [LAYOUTS[v.layout] if g is None else g for g in geometries]
    keys = [(gi, ins, pname, angles) for gi in range(len(geoms)) for ins in insertions
            for pname, angles in plist]
    drafts = [draft(v, v_name, angles, topology, ins, geoms[gi], lift, None, pname)
              for gi, ins, pname, angles in keys]
    if v.rest == "draped":
        return drafts
    if v.rest in ("tone", "tone_shared"):
        return form_found(drafts, [geoms[k[0]] for k in keys],
                          rule="shared" if v.rest == "tone_shared" else "least_norm", memo=memo)
    # reference: the form-found networks of the reference posture keep their rest
    # lengths in every posture
    ref_angles = POSTURES[REFERENCE_POSTURE]
    ref_keys = [(gi, ins) for gi in range(len(geoms)) for ins in insertions]
    ref = form_found([draft(v, v_name, ref_angles, topology, ins, geoms[gi], lift, None,
                            REFERENCE_POSTURE) for gi, ins in ref_keys],
                     [geoms[gi] for gi, _ in ref_keys], memo=memo)
    ref = dict(zip(ref_keys, ref))
    out = []
    for (gi, ins, pname, angles), d in zip(keys, drafts):
        r = ref[(gi, ins)]
        if np.allclose(angles, ref_angles):
            out.append(remodel(r, extras={"case": dict(d.extras["case"])}))
        else:
            out.append(remodel(d, rest=r.named_rest_lengths(),
                               extras={"_form": r.extras["_form"]}))
    return out


def winslow(posture="extended", topology: str = "without_transverse",
            insertion: str = "proximal", loading="extensor", *, variant=DEFAULT_VARIANT,
            geometry: Geometry | None = None, lift: float = 0.05,
            name: str | None = None) -> Model:
    """Winslow's rhombus on the finger in ``posture`` (name or (MCP, PIP, DIP)
    degrees), ``topology`` 'without_transverse' or 'with_transverse',
    ``insertion`` of the cross strings 'proximal' or 'distal', loaded by
    ``loading`` (a name from `LOADINGS` or (EE, DI, PI) newtons), for a
    ``variant`` (name in `VARIANTS` or a `Variant`) of the modelling choices.

    ``geometry`` replaces the variant's layout (`LAYOUTS[variant.layout]`),
    e.g. a sampled finger.  Strings start ``lift`` mm above the bone surfaces;
    rest lengths and the start follow ``variant.rest`` (see `networks`).
    ``model.extras['case']`` records the factors and the variant;
    ``extras['_form']`` the form-finding of form-found variants (tensions,
    residual at the drawing, how far settling moved a node)."""
    p = posture if isinstance(posture, str) else ("mcp{:g}-pip{:g}-dip{:g}".format(
        *posture_angles(posture)), posture_angles(posture))
    m = networks(variant, topology, [p], [insertion], [geometry], lift)[0]
    return with_loading(m, loading, name)

"""A generic 3-D index finger and Winslow's rhombus draped over it (paper §II-C,
Figs. 3 and 4), with the study's variants (issue 11).  One job per module:

* `anatomy` — the catalogue: bones, segment lengths, postures, loadings, node
  layouts (`Geometry`, `SCHEMATIC`, `ANATOMICAL`) and the study's `VARIANTS`,
  every number with its source;
* `network` — kinematics (`finger`: joints and bone frames in a posture) and
  drafting (the network drawn on the bones, `drape`, `loads_for`,
  `with_loading`);
* `form` — form-finding under the muscle tone (`form_find`), the batched
  settling, and `solve_networks` (one batched solve of networks of any fingers);
* `build` — the study's networks (`networks`, `winslow`): drafts given rest
  lengths by the variant's rule;
* `analysis` — reading a solution (`lateral_band_angle_at_pip`,
  `mirror_name`, `inside_bones`);
* `draw` — Fig. 3 (`draw_network`) and ``python -m ti_tendon.finger``.

Everything public is importable from here: ``from ti_tendon import finger;
finger.winslow("flexed")``.
"""
from .analysis import inside_bones, lateral_band_angle_at_pip, mirror_name
from .anatomy import (ANATOMICAL, BANDS, BONE_RADIUS, BONES, DEFAULT_VARIANT, EXTENSOR_LINE,
                      INPUT_TENDON_LENGTH, INSERTION_FRACTION, INSERTIONS, INTEROSSEOUS_LINE,
                      JOINTS, LAYOUT, LAYOUTS, LOADINGS, MIDLINE, POSTURES, PS_OFFSET,
                      REFERENCE_POSTURE, REST_RULES, SCHEMATIC, SEGMENT_LENGTH, SEGMENTS, SIDES,
                      TENDON_MODULUS, TENDON_RADIUS, TONE, TOPOLOGIES, TS_OFFSET, VARIANTS,
                      Geometry, Variant, get_variant)
from .build import networks, winslow
from .draw import draw_network, main
from .form import (FORM_REGULARISATION, SETTLE_MAX_ITER, bone_gap, finger_step_caps, form_find,
                   network_key, solve_networks)
from .network import (Finger, draft, drape, finger, input_directions, loads_for, named_postures,
                      path_lengths, posture_angles, string_names, with_loading)

__all__ = [
    "ANATOMICAL", "BANDS", "BONE_RADIUS", "BONES", "DEFAULT_VARIANT", "EXTENSOR_LINE",
    "FORM_REGULARISATION", "INPUT_TENDON_LENGTH", "INSERTION_FRACTION", "INSERTIONS",
    "INTEROSSEOUS_LINE", "JOINTS", "LAYOUT", "LAYOUTS", "LOADINGS", "MIDLINE", "POSTURES",
    "PS_OFFSET", "REFERENCE_POSTURE", "REST_RULES", "SCHEMATIC", "SEGMENT_LENGTH", "SEGMENTS",
    "SETTLE_MAX_ITER", "SIDES", "TENDON_MODULUS", "TENDON_RADIUS", "TONE", "TOPOLOGIES",
    "TS_OFFSET", "VARIANTS", "Finger", "Geometry", "Variant", "bone_gap", "draft", "drape",
    "draw_network", "finger", "finger_step_caps", "form_find", "get_variant", "input_directions",
    "inside_bones",
    "lateral_band_angle_at_pip", "loads_for", "main", "mirror_name", "named_postures", "network_key",
    "networks",
    "path_lengths", "posture_angles", "solve_networks", "string_names", "winslow", "with_loading",
]

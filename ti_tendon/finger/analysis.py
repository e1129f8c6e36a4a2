"""Reading a solved finger network: where the lateral band crosses the PIP,
mirror-image elements, how deep nodes sit inside the bones."""
from __future__ import annotations

import math

import numpy as np

from ..model import Model
from ..physics import capsule_closest_point


def lateral_band_angle_at_pip(model: Model, positions: np.ndarray, side: str = "r") -> float:
    """Where the lateral band crosses the PIP (Harris & Rutledge 1972): the
    angle (degrees) of its crossing point round the joint from dorsal (0°)
    towards its side (90° = level with the joint centre, > 90° palmar of it),
    in the plane through the PIP centre that bisects the proximal and middle
    phalanges.  ``positions`` (N, 3) of all nodes."""
    pip = positions[model.node_index("PIP")]
    a = pip - positions[model.node_index("MCP")]
    c = positions[model.node_index("DIP")] - pip
    normal = a / np.linalg.norm(a) + c / np.linalg.norm(c)
    normal /= np.linalg.norm(normal)
    side_axis = np.array([0.0, 1.0 if side == "r" else -1.0, 0.0])
    dorsal = np.cross(normal, np.array([0.0, 1.0, 0.0]))   # x × y = z at 0° flexion
    dorsal /= np.linalg.norm(dorsal)
    p = positions[model.paths[model.element_index(f"lateral_band_{side}")]]
    h = (p - pip) @ normal
    k = int(np.nonzero(np.diff(np.sign(h)) != 0)[0][0]) if np.any(np.diff(np.sign(h))) else (
        int(np.argmin(np.abs(h))) if len(h) > 1 else 0)
    k = min(k, len(p) - 2)
    t = h[k] / (h[k] - h[k + 1]) if h[k] != h[k + 1] else 0.0
    q = p[k] + t * (p[k + 1] - p[k]) - pip
    return float(math.degrees(math.atan2(q @ side_axis, q @ dorsal)))


def mirror_name(element: str) -> str:
    """The mirror-image element (radial ↔ ulnar); midline elements map to themselves."""
    if element == "DI":
        return "PI"
    if element == "PI":
        return "DI"
    if element.endswith("_r"):
        return element[:-2] + "_u"
    if element.endswith("_u"):
        return element[:-2] + "_r"
    return element


def inside_bones(model: Model, positions: np.ndarray, tol: float = 1e-6,
                 radii=None) -> np.ndarray:
    """Depth (mm) by which each contact node lies inside its deepest bone
    capsule (0 when outside every bone), for positions (N, 3).  ``radii``
    (n_bones,) mm: the network's bone radii where they are not the model's
    (network b of a batch of several fingers: `Result.radii` (b))."""
    radius = model.bone_radius if radii is None else np.asarray(radii, float)
    depth = np.zeros(model.n_nodes)
    for c, (ia, ib) in enumerate(model.bone_nodes):
        axis_point, _ = capsule_closest_point(positions, positions[ia], positions[ib])
        dist = np.linalg.norm(positions - axis_point, axis=1)
        depth = np.maximum(depth, radius[c] * (1 - tol) - dist)
    depth[~model.contact] = 0.0
    return np.maximum(depth, 0.0)

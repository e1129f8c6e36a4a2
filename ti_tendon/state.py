"""Per-network quantities (`Params`) and solver state (`State`) for B networks of one `Model`.

The roles follow MuJoCo's mjModel / mjData and Warp's Model / State:

* `Model` (ti_tendon.model) — topology and defaults, immutable;
* `Params` — what differs between the B networks of one batch: rest lengths,
  stiffnesses, loads, the positions of the supports and the bone radii;
* `State` — what a solve changes and a warm start needs: positions, velocity
  and momentum counter (relaxation), and the contact set (which bone each node
  touches).

Units: mm, N.  All arrays have a leading batch axis B.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Params:
    """Per-network quantities of B networks of one model (internal elements)."""

    rest_length: np.ndarray   # (B, E_internal) mm
    stiffness: np.ndarray     # (B, E_internal) E·A, N
    loads: np.ndarray         # (B, N, 3) N
    supports: np.ndarray      # (B, N, 3) mm: positions that place the fixed nodes
    # (B, n_bones) mm: each network's bone radii, so one batch can hold fingers of
    # different sizes; None: the model's radii in every network
    bone_radius: np.ndarray | None = None
    # (B, N) mm: each network's largest relaxation step per node (default: the
    # model's `Model.step_cap`, the same in every network); a batch of several
    # fingers passes each finger's own, so its answers equal the finger solved alone
    step_cap: np.ndarray | None = None

    @property
    def batch(self) -> int:
        return self.loads.shape[0]

    @property
    def k_axial(self) -> np.ndarray:
        """(B, E_internal) axial stiffness EA/L0, N/mm."""
        return self.stiffness / self.rest_length

    def peak_load(self) -> np.ndarray:
        """(B,) the largest load magnitude of each network, N."""
        return np.sqrt(np.einsum("bnc,bnc->bn", self.loads, self.loads).max(axis=1))

    def radii(self, model) -> np.ndarray:
        """(B, n_bones) each network's bone radii, mm (the model's where unset)."""
        if self.bone_radius is not None:
            return self.bone_radius
        return np.broadcast_to(model.bone_radius, (self.batch, len(model.bone_radius)))

    def caps(self, default: np.ndarray) -> np.ndarray:
        """(B, N) each network's step caps, mm (``default`` (N,) where unset)."""
        if self.step_cap is not None:
            return self.step_cap
        return np.broadcast_to(default, (self.batch, len(default)))

    def take(self, index) -> "Params":
        """The networks ``index`` (an index array or mask) as their own Params."""
        return Params(self.rest_length[index], self.stiffness[index], self.loads[index],
                      self.supports[index],
                      None if self.bone_radius is None else self.bone_radius[index],
                      None if self.step_cap is None else self.step_cap[index])


@dataclass
class State:
    """What changes during a solve, for B networks: positions (B, N, 3) mm,
    velocity (B, N, 3) mm per sweep, the momentum counter (B,), and the contact
    set: ``contact_bone`` (B, N), the bone each node touches (-1: none), and
    ``contact_bone_second`` (B, N), a second bone it touches in a crease."""

    positions: np.ndarray
    velocity: np.ndarray
    momentum_count: np.ndarray
    contact_bone: np.ndarray | None = None
    contact_bone_second: np.ndarray | None = None
    # exact strings (issue 19): each named string's bridge points between the
    # bones it wraps, (B, n_elements) counts and (B, n_elements, M, 3) points, mm
    bridge_count: np.ndarray | None = None
    bridge_points: np.ndarray | None = None
    # and the bone each piece of its path wraps with the sense of rotation it
    # is held to, and the crease the point it starts at is held on,
    # (B, n_elements, M + 1, 3) int: (bone, ±1, crease), (-1, 0, -1) for straight
    # from a free point (`ti_tendon.kernels.paths`)
    path_stick: np.ndarray | None = None

    def path_sticks(self, batch: int, n_elements: int, slots: int) -> np.ndarray:
        """The held bone and side of every piece of every string's path: the
        state's own (a warm start) or none."""
        shape = (n_elements, slots + 1, 3)
        if self.path_stick is None or self.path_stick.shape[1:] != shape:
            out = np.zeros((batch,) + shape, np.int32)
            out[..., 0] = -1
            out[..., 2] = -1
            return out
        return np.ascontiguousarray(np.broadcast_to(self.path_stick, (batch,) + shape),
                                    np.int32).copy()

    def bridges(self, batch: int, n_elements: int, slots: int):
        """(counts, points) of the strings' bridge points for a solve: the state's
        own (a warm start) or none (a cold start: every path starts as its chord)."""
        if (self.bridge_count is None or self.bridge_points is None
                or self.bridge_points.shape[1:] != (n_elements, slots, 3)):
            return (np.zeros((batch, n_elements), np.int32),
                    np.zeros((batch, n_elements, slots, 3)))
        return (np.broadcast_to(self.bridge_count, (batch, n_elements)).copy(),
                np.broadcast_to(self.bridge_points, (batch, n_elements, slots, 3)).copy())

    @classmethod
    def at(cls, positions: np.ndarray) -> "State":
        """A state at rest at ``positions`` (B, N, 3), no contacts known."""
        positions = np.array(positions, dtype=float)
        return cls(positions, np.zeros_like(positions),
                   np.zeros(positions.shape[0], np.int32),
                   np.full(positions.shape[:2], -1, np.int32))

    @property
    def batch(self) -> int:
        return self.positions.shape[0]

    def take(self, index) -> "State":
        """The networks ``index`` as their own State."""
        cb = None if self.contact_bone is None else self.contact_bone[index]
        c2 = None if self.contact_bone_second is None else self.contact_bone_second[index]
        bc = None if self.bridge_count is None else self.bridge_count[index]
        bp = None if self.bridge_points is None else self.bridge_points[index]
        ps = None if self.path_stick is None else self.path_stick[index]
        return State(self.positions[index], self.velocity[index], self.momentum_count[index],
                     cb, c2, bc, bp, ps)


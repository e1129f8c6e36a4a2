"""Results of a solve: batched numpy arrays and the JSON dict of the contract.

All arrays have a leading batch axis B.  Forces in N, lengths in mm.
`reaction` is the force each support exerts on the network (zero on free
nodes), so Σ reactions + Σ loads = 0 for each network.  A bone's contact force
is the force the strings press onto it; it is handed to the bone's end nodes by
the lever rule and so also appears in their reactions.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .model import BONE, ROD, SPHERE, STRING, Model
from .state import State


def sampled_path(model, positions, radii, state, b: int, k: int) -> np.ndarray:
    """(P, 3) mm: named element k's path at ``positions`` (N, 3) of network b —
    its nodes, or for an exact string over bones (``state``'s bridge points and
    held sides, `ti_tendon.state.State`) its straight pieces and arcs sampled
    about every millimetre (`ti_tendon.paths.path_points`)."""
    pos, path, m = np.asarray(positions, float), model.paths[k], model
    if (m.elements[k].kind != STRING or not m.has_bones or state is None
            or state.bridge_count is None):
        return pos[path]
    from .paths import path_points
    caps = [(pos[i], pos[j], r, kind) for (i, j), r, kind
            in zip(m.bone_nodes, radii, m.bone_kind)]
    n = int(state.bridge_count[b, k])
    bridges = state.bridge_points[b, k, :n] if n else ()

    def skip(node):
        return {c for c, ends in enumerate(m.bone_nodes) if node in ends}
    sticks = state.path_stick[b, k] if state.path_stick is not None else None
    return path_points(pos[path[0]], pos[path[-1]], caps, bridges, skip(path[0]),
                       skip(path[-1]), sticks=sticks)


@dataclass
class Result:
    model: Model
    state: State                    # positions, velocity, momentum count, contact set
    rest_length: np.ndarray         # (B, E_internal) mm
    stiffness: np.ndarray           # (B, E_internal) E·A, N
    loads: np.ndarray               # (B, N, 3) N
    tension_internal: np.ndarray    # (B, E_internal) N (negative = rod in compression)
    node_force: np.ndarray          # (B, N, 3) gathered force: elements + load + contact shares
    contact_force: np.ndarray       # (B, N, 3) force bones exert on nodes
    contact_bone: np.ndarray        # (B, N) bone index touching the node, -1 if none
    iterations: np.ndarray          # (B,) sweeps
    residual: np.ndarray            # (B,) N, largest unbalanced force on a free node
    tolerance: np.ndarray           # (B,) N
    converged: np.ndarray           # (B,) bool
    method: str = "relax"           # the solver that produced it: relax, jacobi, newton
    precision: str = "f64"
    fallback: np.ndarray | None = None   # (B,) bool: Newton handed the network to the relaxation
    # a node in a crease touches two bones: the second one and its part of contact_force
    contact_bone_second: np.ndarray | None = None    # (B, N), -1 if none
    contact_force_second: np.ndarray | None = None   # (B, N, 3) N
    # exact strings (issue 19): each named string's path length, mm (B, n_elements;
    # rods and bones: their chord), and the force the strings press onto each
    # bone, N (B, n_bones, 3)
    string_length: np.ndarray | None = None
    bone_press: np.ndarray | None = None
    bone_radius: np.ndarray | None = None       # (B, n_bones) mm; None: the model's

    def radii(self, b: int) -> np.ndarray:
        """(n_bones,) the bone radii of network ``b``, mm."""
        return self.model.bone_radius if self.bone_radius is None else self.bone_radius[b]

    def method_of(self, b: int = 0) -> str:
        """The solver that produced network ``b``: 'relax', 'jacobi', 'newton', or
        'relax' for a network Newton handed to the relaxation."""
        if self.fallback is not None and bool(self.fallback[b]):
            return "relax"
        return self.method

    def take(self, index) -> "Result":
        """The networks ``index`` (index array or mask) as their own Result."""
        import dataclasses
        batched = {f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)
                   if isinstance(getattr(self, f.name), np.ndarray)}
        return dataclasses.replace(self, state=self.state.take(index), **batched)

    # ---- arrays -----------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(B, N, 3) node positions, mm (user nodes first, then particles)."""
        return self.state.positions

    @property
    def batch(self) -> int:
        return self.positions.shape[0]

    def _per_element(self, values: np.ndarray, how) -> np.ndarray:
        owner = self.model.owner
        out = np.empty(values.shape[:-1] + (self.model.n_elements,))
        for k in range(self.model.n_elements):
            out[..., k] = how(values[..., owner == k], axis=-1)
        return out

    @cached_property
    def segment_length(self) -> np.ndarray:
        """(B, E_internal) current chord length of each internal element, mm."""
        e = self.model.ends
        return np.linalg.norm(self.positions[:, e[:, 1]] - self.positions[:, e[:, 0]], axis=2)

    def path(self, b: int, k: int) -> np.ndarray:
        """(P, 3) the points of named element k's path in network b, mm: its nodes
        (chain strings, rods, bones), or for an exact string over bones its
        straight pieces and arcs sampled about every millimetre."""
        if self.string_length is not None:
            return sampled_path(self.model, self.positions[b], self.radii(b), self.state, b, k)
        return self.positions[b][self.model.paths[k]]

    @cached_property
    def tension(self) -> np.ndarray:
        """(B, n_elements) mean tension over each element's segments, N."""
        return self._per_element(self.tension_internal, np.mean)

    @cached_property
    def tension_min(self) -> np.ndarray:
        return self._per_element(self.tension_internal, np.min)

    @cached_property
    def tension_max(self) -> np.ndarray:
        return self._per_element(self.tension_internal, np.max)

    @cached_property
    def length(self) -> np.ndarray:
        """(B, n_elements) current path length of each element, mm."""
        if self.string_length is not None:
            chord = self._per_element(self.segment_length, np.sum)
            strings = np.array([e.kind == STRING for e in self.model.elements])
            return np.where(strings[None, :], self.string_length, chord)
        return self._per_element(self.segment_length, np.sum)

    @cached_property
    def strain(self) -> np.ndarray:
        """(B, n_elements) engineering strain L/L0 − 1 over the whole element."""
        rest = self._per_element(self.rest_length, np.sum)
        return self.length / rest - 1.0

    @cached_property
    def slack(self) -> np.ndarray:
        """(B, n_elements) True for a string carrying no tension anywhere."""
        kinds = np.array([e.kind for e in self.model.elements])
        return (kinds == STRING)[None, :] & (self.tension_max <= 0.0)

    @cached_property
    def reaction(self) -> np.ndarray:
        """(B, N, 3) force of the supports on the network, N: at fixed nodes, and
        the normal force at plane-held nodes; zero at free nodes."""
        r = -self.node_force.copy()
        pn = self.model.plane_normal[None]
        on_plane = np.any(self.model.plane_normal != 0, axis=1)
        # a plane-held node: the plane pushes along its normal only
        r[:, on_plane] = (np.sum(r * pn, axis=2, keepdims=True) * pn)[:, on_plane]
        r[:, ~(self.model.fixed | on_plane)] = 0.0
        return r

    @cached_property
    def bone_contact_force(self) -> np.ndarray:
        """(B, n_bones, 3) total force the strings press onto each bone, N."""
        nb = len(self.model.bone_names)
        out = np.zeros((self.batch, nb, 3))
        for b in range(self.batch):
            first = self.contact_force[b]
            if self.contact_bone_second is not None:
                second = self.contact_bone_second[b] >= 0
                first = first - self.contact_force_second[b]
                np.add.at(out[b], self.contact_bone_second[b][second],
                          -self.contact_force_second[b][second])
            touching = self.contact_bone[b] >= 0
            np.add.at(out[b], self.contact_bone[b][touching], -first[touching])
        if self.bone_press is not None:
            out += self.bone_press
        return out

    @cached_property
    def node_residual(self) -> np.ndarray:
        """(B, N) unbalanced force on each free node after its constraint, N."""
        r = self.node_force + self.contact_force
        pn = self.model.plane_normal[None]
        r = r - np.sum(r * pn, axis=2, keepdims=True) * pn
        out = np.linalg.norm(r, axis=2)
        out[:, self.model.fixed] = 0.0
        return out

    # ---- names ------------------------------------------------------------
    def node_label(self, i: int) -> str:
        """A node's name; particles are named 'string#k' (k-th along the string)."""
        m = self.model
        if i < m.n_user_nodes:
            return m.node_names[i]
        for e, path in zip(m.elements, m.paths):
            hits = np.nonzero(path == i)[0]
            if hits.size:
                return f"{e.name}#{int(hits[0])}"
        return f"#{i}"

    def diagnostics(self, b: int = 0, worst: int = 5) -> dict:
        """Why network ``b`` did not converge: worst nodes and mechanisms."""
        m = self.model
        res = self.node_residual[b]
        order = np.argsort(res)[::-1][:worst]
        # A loaded node is a mechanism when no chain of taut strings (or rods,
        # bones) ties it to a support: nothing can balance its load.
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        carrying = (self.tension_internal[b] > 0) | (m.kind != STRING)
        e = m.ends[carrying]
        graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m.n_nodes,) * 2)
        _, label = connected_components(graph, directed=False)
        grounded = np.zeros(label.max() + 1, bool)
        grounded[label[m.fixed | np.any(m.plane_normal != 0, axis=1)]] = True
        loaded = np.linalg.norm(self.loads[b], axis=1) > 0
        mech = [self.node_label(i) for i in np.nonzero(loaded & ~grounded[label] & ~m.fixed)[0]]
        out = {"worst_nodes": [{"node": self.node_label(int(i)), "residual": float(res[i])}
                               for i in order if res[i] > self.tolerance[b]],
               "tolerance": float(self.tolerance[b])}
        if mech:
            out["mechanism"] = mech
            out["why"] = ("mechanism: loaded node(s) " + ", ".join(mech)
                          + " tied to no support by taut elements")
        elif not self.converged[b]:
            out["why"] = ("iteration limit reached before the unbalanced force fell "
                          "below the tolerance")
        return out

    # ---- the JSON contract -------------------------------------------------
    def to_dict(self, b: int = 0) -> dict:
        """Network ``b`` as the JSON result of the contract (README)."""
        m = self.model
        pos, reac = self.positions[b], self.reaction[b]
        nodes = {}
        for i, name in enumerate(m.node_names):
            entry = {"position": pos[i].tolist()}
            if m.fixed[i] or np.any(m.plane_normal[i] != 0):
                entry["reaction"] = reac[i].tolist()
            nodes[name] = entry
        groups = {STRING: {}, ROD: {}, BONE: {}}
        bone_k = {name: k for k, name in enumerate(m.bone_names)}
        for k, e in enumerate(m.elements):
            if e.kind == BONE:
                groups[BONE][e.name] = {
                    "contact_force": self.bone_contact_force[b, bone_k[e.name]].tolist(),
                    "tension": float(self.tension[b, k]),
                }
                continue
            entry = {"tension": float(self.tension[b, k]), "length": float(self.length[b, k]),
                     "strain": float(self.strain[b, k])}
            if e.kind == STRING:
                entry["slack"] = bool(self.slack[b, k])
                if e.law != "linear":
                    entry["law"] = e.law
            if e.segments > 1:
                entry["tension_min"] = float(self.tension_min[b, k])
                entry["tension_max"] = float(self.tension_max[b, k])
            entry["path"] = self.path(b, k).tolist()
            groups[e.kind][e.name] = entry
        for c, kind in enumerate(m.bone_kind):   # spheres: bones that are no element
            if kind == SPHERE:
                groups[BONE][m.bone_names[c]] = {
                    "contact_force": self.bone_contact_force[b, c].tolist(), "tension": 0.0,
                    "shape": "sphere"}
        for c, e in enumerate(m.elements):
            if e.kind == BONE and e.shape != "capsule":
                groups[BONE][e.name]["shape"] = e.shape
        out = {"name": m.name, "converged": bool(self.converged[b]),
               "method": self.method_of(b),
               # (exact: every string one element over the bones; the chain otherwise)
               "string_model": "exact" if self.string_length is not None else "chain",
               "iterations": int(self.iterations[b]), "residual": float(self.residual[b]),
               "tolerance": float(self.tolerance[b]),
               "nodes": nodes, "strings": groups[STRING], "rods": groups[ROD],
               "bones": groups[BONE]}
        if not self.converged[b]:
            out["diagnostics"] = self.diagnostics(b)
        return out

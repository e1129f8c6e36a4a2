"""The candidate models of planar inference: a 5 x 5 lattice of strings.

Paper §II-B.1: every individual is a network of 25 nodes in a regular 5 x 5
layout spanning the target's bounding box, joined by 72 links — 20 horizontal,
20 vertical and 2 x 16 diagonal; the two diagonals of a cell cross without
touching (there is no node at the crossing).  The nodes where the target has
input and grounded nodes are the lattice's input and (fixed) grounded nodes;
the others are free.  E and A are the same for every link and every
individual; the genome is the 72 rest lengths (mm), so a link whose rest length
is longer than the distance its ends ever reach stays slack — it is, in effect,
absent — and that is how topology is searched.

Numbering.  Node ``(row, col)`` (row 0 at the bottom, col 0 at the left) has
index ``row * 5 + col`` and name ``r{row}c{col}``.  Links are numbered
horizontal first (``h`` rows bottom to top, left to right), then vertical
(``v``), then the up-right diagonals (``d``, from (r, c) to (r+1, c+1)) and the
up-left diagonals (``u``, from (r, c+1) to (r+1, c)); a link is named
``{kind}_r{row}c{col}`` after the lower-left node of its cell (its first
node, except for ``u``).

`Lattice.model` is an ordinary `Model` (strings only), so any batch of genomes
is solved with ``solve(lattice.model, rest_length=genomes, loads=...)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..builder import ModelBuilder
from ..model import Model
from .loads import nodal_loads
from .targets import GRID, Target


def grid_links(n: int = GRID) -> tuple[np.ndarray, list[str]]:
    """Links of an n x n lattice: (L, 2, 2) array of ((row, col), (row, col)) and names."""
    links, names = [], []
    for kind, (dr0, dc0, dr1, dc1) in (("h", (0, 0, 0, 1)), ("v", (0, 0, 1, 0)),
                                       ("d", (0, 0, 1, 1)), ("u", (0, 1, 1, 0))):
        for r in range(n):
            for c in range(n):
                a, b = (r + dr0, c + dc0), (r + dr1, c + dc1)
                if max(a + b) < n and min(a + b) >= 0:
                    links.append((a, b))
                    names.append(f"{kind}_r{r}c{c}")
    return np.array(links, dtype=int).reshape(-1, 2, 2), names


@dataclass(frozen=True)
class Lattice:
    """A 5 x 5 lattice fitted to a target (see the module docstring)."""

    model: Model
    n: int                      # nodes per side
    link_rc: np.ndarray         # (L, 2, 2) int: ((row, col), (row, col)) per link
    link_nodes: np.ndarray      # (L, 2) int node indices
    span: np.ndarray            # (L,) distance between the link's nodes at rest, mm
    input_index: np.ndarray     # (n_inputs,) lattice node index of each target input
    grounded_index: np.ndarray  # (n_grounded,) lattice node index of each grounded node
    node_rc: np.ndarray         # (N, 2) int (row, col) of each node

    @property
    def n_links(self) -> int:
        return self.link_rc.shape[0]

    @property
    def n_nodes(self) -> int:
        return self.n * self.n

    def node(self, row: int, col: int) -> int:
        return row * self.n + col

    def loads(self, tests) -> np.ndarray:
        """Nodal loads (T, N, 3) for tests (T, n_inputs, 3)."""
        return nodal_loads(tests, self.input_index, self.n_nodes)

    def relative(self, rest) -> np.ndarray:
        """Rest lengths as multiples of each link's span (..., L)."""
        return np.asarray(rest, float) / self.span

    def patch(self, node_a: int, node_b: int) -> np.ndarray:
        """(L,) bool: the links with both ends in the rectangle of nodes spanned by
        nodes ``node_a`` and ``node_b`` (rows and columns between theirs,
        inclusive) — the patch that two-point crossover swaps."""
        ra, ca = self.node_rc[node_a]
        rb, cb = self.node_rc[node_b]
        r0, r1 = sorted((ra, rb))
        c0, c1 = sorted((ca, cb))
        rc = self.link_rc
        inside = ((rc[..., 0] >= r0) & (rc[..., 0] <= r1) & (rc[..., 1] >= c0)
                  & (rc[..., 1] <= c1))
        return inside.all(axis=1)

    def with_rest_lengths(self, rest) -> Model:
        """The lattice as a model file-ready `Model` with these rest lengths."""
        return self.model.with_rest_lengths(np.asarray(rest, float))


def build_lattice(target: Target, n: int = GRID) -> Lattice:
    """The n x n lattice spanning ``target``'s bounding box, with fixed nodes at
    its grounded nodes and input nodes at its inputs; links get the target's
    lattice E and A (``[inference] lattice``) and rest length = span."""
    if n != GRID:
        raise ValueError(f"targets are placed on a {GRID}x{GRID} grid")
    (x0, y0), (x1, y1) = target.box
    xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
    grounded = {target.grid_rc[g] for g in target.grounded}
    b = ModelBuilder(f"{target.name} lattice {n}x{n}")
    node_rc = []
    for r in range(n):
        for c in range(n):
            b.add_node(f"r{r}c{c}", [xs[c], ys[r], 0.0], fixed=(r, c) in grounded)
            node_rc.append((r, c))
    link_rc, names = grid_links(n)
    for (a, c), name in zip(link_rc, names):
        b.add_string(name, f"r{a[0]}c{a[1]}", f"r{c[0]}c{c[1]}",
                     modulus=target.lattice_modulus, area=target.lattice_area)
    b.extras["lattice"] = {"rows": n, "cols": n, "target": target.name}
    model = b.finalize()
    link_nodes = link_rc[:, :, 0] * n + link_rc[:, :, 1]
    span = np.linalg.norm(model.positions[link_nodes[:, 1]] - model.positions[link_nodes[:, 0]],
                          axis=1)
    return Lattice(model=model, n=n, link_rc=link_rc, link_nodes=link_nodes, span=span,
                   input_index=np.array([target.grid_rc[i][0] * n + target.grid_rc[i][1]
                                         for i in target.inputs]),
                   grounded_index=np.array([target.grid_rc[g][0] * n + target.grid_rc[g][1]
                                            for g in target.grounded]),
                   node_rc=np.array(node_rc))

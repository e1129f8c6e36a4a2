"""Variation and selection operators of both searches (paper §II-B.3, §II-E).

Every operator is a pure function of a numpy ``Generator``.  Its parameters
come from a config (`GAConfig` or `EEAConfig`, fields `VARIATION_FIELDS`);
a keyword given explicitly overrides the config's value.  There are no
defaults here: an operator called with neither raises ``TypeError``.

* `init_population` — rest lengths uniform in ``init_range`` × span.
* `mutate` — Gaussian point mutation: each link is picked with probability
  ``mutation_links / L`` (at least one link per child), and its rest length
  gets a zero-mean normal step of ``mutation_sigma`` × its span; rest lengths
  are clamped to ``clamp`` × span.
* `crossover` — two-point crossover (paper §II-B.3): two random distinct
  lattice nodes span a rectangle of rows × columns; all links with both ends in
  it are swapped (`Lattice.patch`).
* `gaussian_crossover` — per link ``a + w (b − a)`` and ``b + w' (a − b)``, w, w'
  ~ N(0, ``crossover_sigma``²) (paper §II-E), clamped.
* `make_children` — one generation's children of a population: random pairs,
  crossover with probability ``crossover_rate`` (the config's kind), mutation
  with probability ``mutation_rate``, and for every child the parent it
  competes with by deterministic crowding (Mahfoud 1992; `crowding_pairing`,
  distance = `genome_distance`).
* `crowding_replace` — a child replaces its rival when its fitness is at least
  as high (``>=`` lets neutral variants drift; NaN never wins).

The random draws of each operator are in a fixed order (documented at each),
so a run is reproducible by seed.
"""
from __future__ import annotations

import numpy as np

from .lattice import Lattice


def _param(config, name, value):
    if value is not None:
        return value
    if config is None:
        raise TypeError(f"give a config or {name}=")
    return getattr(config, name)


def init_population(rng: np.random.Generator, lattice: Lattice, n: int, config=None, *,
                    init_range=None) -> np.ndarray:
    """(n, L) random genomes: rest lengths uniform in ``init_range`` × span
    (one ``uniform`` draw of n × L).  ``config`` may also be the range itself
    (a pair), for backward compatibility."""
    if isinstance(config, (tuple, list)):
        config, init_range = None, config
    lo, hi = _param(config, "init_range", init_range)
    return rng.uniform(lo, hi, size=(n, lattice.n_links)) * lattice.span


def mutate(rng: np.random.Generator, rest: np.ndarray, lattice: Lattice, config=None, *,
           links=None, sigma=None, clamp=None) -> np.ndarray:
    """Gaussian point mutation of genomes (n, L) (a new array; module docstring).
    Draws: ``random`` (n, L), ``integers`` (n,), ``normal`` (n, L)."""
    links = _param(config, "mutation_links", links)
    sigma = _param(config, "mutation_sigma", sigma)
    clamp = _param(config, "clamp", clamp)
    rest = np.array(rest, dtype=float, copy=True)
    n, L = rest.shape
    pick = rng.random((n, L)) < min(1.0, links / L)
    force = rng.integers(0, L, size=n)          # at least one link per child
    pick[np.arange(n), force] = True
    step = rng.normal(0.0, sigma, size=(n, L)) * lattice.span
    rest = np.where(pick, rest + step, rest)
    return np.clip(rest, clamp[0] * lattice.span, clamp[1] * lattice.span)


def crossover(rng: np.random.Generator, a: np.ndarray, b: np.ndarray,
              lattice: Lattice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two-point crossover of genomes a, b (L,): two random distinct nodes span a
    patch; returns (child of a, child of b, patch mask (L,)) — the children are
    a and b with the patch's links swapped.  Draws: one ``choice`` of 2 nodes."""
    i, j = rng.choice(lattice.n_nodes, size=2, replace=False)
    mask = lattice.patch(int(i), int(j))
    ca, cb = np.array(a, float, copy=True), np.array(b, float, copy=True)
    ca[mask], cb[mask] = b[mask], a[mask]
    return ca, cb, mask


def gaussian_crossover(rng: np.random.Generator, a, b, lattice: Lattice, config=None, *,
                       sigma=None, clamp=None) -> tuple[np.ndarray, np.ndarray]:
    """Children of parent pairs a, b (n, L): ``a + w (b − a)`` and ``b + w' (a − b)``
    with w, w' ~ N(0, sigma²) per link, clamped to ``clamp`` × span.  Draws: one
    ``normal`` of (2, n, L)."""
    sigma = _param(config, "crossover_sigma", sigma)
    clamp = _param(config, "clamp", clamp)
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    w = rng.normal(0.0, sigma, size=(2,) + a.shape)
    lo, hi = clamp[0] * lattice.span, clamp[1] * lattice.span
    ca = np.clip(a + w[0] * (b - a), lo, hi)
    cb = np.clip(b + w[1] * (a - b), lo, hi)
    return ca, cb


def genome_distance(a, b, lattice: Lattice) -> np.ndarray:
    """Euclidean distance of rest lengths in units of span (over the last axis)."""
    return np.linalg.norm((np.asarray(a) - np.asarray(b)) / lattice.span, axis=-1)


def crowding_pairing(d_a_ca, d_b_cb, d_a_cb, d_b_ca) -> np.ndarray:
    """Deterministic crowding: True where child a competes with parent a (and
    child b with parent b), i.e. d(a, ca) + d(b, cb) <= d(a, cb) + d(b, ca);
    False where the children compete crosswise."""
    return np.asarray(d_a_ca) + np.asarray(d_b_cb) <= np.asarray(d_a_cb) + np.asarray(d_b_ca)


def crowding_replace(parent_fitness, child_fitness) -> np.ndarray:
    """True where the child replaces the parent it competes with: child ≥ parent
    (NaN fitness never wins)."""
    c = np.nan_to_num(np.asarray(child_fitness, float), nan=-np.inf)
    p = np.nan_to_num(np.asarray(parent_fitness, float), nan=-np.inf)
    return c >= p


def make_children(rng: np.random.Generator, rest: np.ndarray, lattice: Lattice, config):
    """One generation's children of genomes ``rest`` (P, L).

    Draws, in order: ``permutation(P)`` (the pairs); ``random(P/2)`` (which
    pairs cross); then two-point: one `crossover` per crossing pair, in pair
    order — Gaussian: one `gaussian_crossover` for all pairs; then, unless
    ``mutation_rate`` is 1, ``random(P)`` (which children mutate); then one
    `mutate` of all P children.

    Returns (kids (P, L), base (P,): the parent each kid was made from (its warm
    start), rival (P,): the parent it competes with, changed (P,) bool: the kid
    differs from its base parent)."""
    P = rest.shape[0]
    h = P // 2
    order = rng.permutation(P)
    pa, pb = order[0::2], order[1::2]
    A, B = rest[pa], rest[pb]
    do_x = rng.random(h) < config.crossover_rate
    if config.crossover == "two-point":
        ka, kb = A.copy(), B.copy()
        for k in np.nonzero(do_x)[0]:
            ka[k], kb[k], _ = crossover(rng, A[k], B[k], lattice)
    else:
        xa, xb = gaussian_crossover(rng, A, B, lattice, config)
        ka = np.where(do_x[:, None], xa, A)
        kb = np.where(do_x[:, None], xb, B)
    kids = np.concatenate([ka, kb])
    if config.mutation_rate >= 1.0:
        kids = mutate(rng, kids, lattice, config)
    else:
        do_m = rng.random(P) < config.mutation_rate
        mutated = mutate(rng, kids, lattice, config)
        kids = np.where(do_m[:, None], mutated, kids)
    base = np.concatenate([pa, pb])
    changed = np.any(kids != rest[base], axis=1)
    d = lambda x, y: genome_distance(x, y, lattice)
    straight = crowding_pairing(d(A, kids[:h]), d(B, kids[h:]), d(A, kids[h:]), d(B, kids[:h]))
    rival = np.concatenate([np.where(straight, pa, pb), np.where(straight, pb, pa)])
    return kids, base, rival, changed

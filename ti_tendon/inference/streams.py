"""Test streams: which tests (force sets, ``(T, n_inputs, 3)`` N) each command
draws, from which random stream.

A target declares its test *distributions* (`Target.systematic_tests`,
`Target.random_test(s)`); this module says which stream of random numbers
each use draws from, so that a run is reproducible from its seed and two uses
never share a stream by accident:

==================  ===============================================  ===========
use                 stream                                           function
==================  ===============================================  ===========
infer: sequence     ``SeedSequence(seed).spawn(3)[1]``               `infer_sequence`
infer: held-out     ``SeedSequence(seed).spawn(3)[2]``               `infer_heldout`
canonical: tests    ``SeedSequence(seed).spawn(2)[0]``               `canonical_tests`
canonical: held-out ``SeedSequence(seed).spawn(2)[1]``               `canonical_heldout`
explore: held-out   ``SeedSequence(seed, spawn_key=(0,))``           `explore_heldout`
explore: candidates the run's ``candidates`` stream                  `candidates`
==================  ===============================================  ===========

(``infer``'s stream 0 drives the GA; ``explore``'s per-run streams are
`ti_tendon.inference.eea.run_seeds`.)  Systematic tests are not random: the
target's list, in order, the first ``n``.

Known overlap: ``SeedSequence(s).spawn(n)[k]`` does not depend on ``n``, so
for one seed canonical's held-out tests are infer's random test sequence
(and canonical's random tests draw from infer's GA stream).  ``canonical
--group`` on models that ``infer --tests random`` made with the same seed
therefore scores function classes on their training tests.  Kept as it is
(changing it changes the committed ``canonical --group`` numbers); pinned by
tests/test_streams.py.
"""
from __future__ import annotations

import numpy as np

from ..errors import StudyError

DEFAULT_RANDOM_TESTS = 30   # random tests when a command is given no count
DEFAULT_HELDOUT = 100       # held-out tests of infer and canonical --group


def check_kind(target, kind: str) -> None:
    """Refuse a test kind the target does not declare (`StudyError`)."""
    if kind not in target.test_kinds():
        raise StudyError(f"{target.source}: [inference] declares no {kind!r} tests "
                         f"(it has: {', '.join(target.test_kinds())})")


def systematic(target, n: int | None = None) -> np.ndarray:
    """The first ``n`` (default all) of the target's systematic tests;
    `StudyError` if it declares fewer."""
    tests = target.systematic_tests()
    if n is None:
        return tests
    if n > len(tests):
        raise StudyError(f"{target.source}: only {len(tests)} systematic tests are "
                         f"declared, --n-tests {n} asked for")
    return tests[:n]


def _rng(seed: int, n_streams: int, k: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(n_streams)[k])


def infer_sequence(target, kind: str, n: int, seed: int) -> np.ndarray:
    """``infer``'s tests in the order they are added, deterministic in
    ``seed``; a longer run's sequence starts with a shorter one's."""
    check_kind(target, kind)
    if kind == "systematic":
        return systematic(target, n)
    return target.random_tests(_rng(seed, 3, 1), n)


def infer_heldout(target, seed: int, n: int = DEFAULT_HELDOUT) -> np.ndarray | None:
    """``infer``'s ``n`` held-out random tests (None if the target declares no
    random tests)."""
    if target.random is None:
        return None
    return target.random_tests(_rng(seed, 3, 2), n)


def canonical_tests(target, kind: str | None = None, n: int | None = None,
                    seed: int = 0) -> np.ndarray:
    """The tests a canonical form is built on: the target's systematic tests
    (the first ``n``, default all) or ``n`` (default `DEFAULT_RANDOM_TESTS`)
    random ones.  ``kind`` None: the target's default kind."""
    kind = kind or target.default_tests
    check_kind(target, kind)
    if kind == "systematic":
        return systematic(target, n)
    return target.random_tests(_rng(seed, 2, 0), DEFAULT_RANDOM_TESTS if n is None else n)


def canonical_heldout(target, n: int = DEFAULT_HELDOUT, seed: int = 0) -> np.ndarray:
    """Held-out tests for function classes: ``n`` random tests, independent of
    `canonical_tests`, or the systematic tests when the target declares no
    random ones."""
    if target.random is None:
        return target.systematic_tests()
    return target.random_tests(_rng(seed, 2, 1), n)


def explore_heldout_seed(seed: int) -> np.random.SeedSequence:
    """``explore``'s held-out stream (the same for every run and arm)."""
    return np.random.SeedSequence(int(seed), spawn_key=(0,))


def explore_heldout(target, seed: int, n: int, space: str = "declared") -> np.ndarray:
    """``explore``'s ``n`` held-out tests in test space ``space``."""
    return target.random_tests(np.random.default_rng(explore_heldout_seed(seed)), n, space)


def candidates(target, rng: np.random.Generator, n: int, space: str = "declared") -> np.ndarray:
    """``n`` candidate tests drawn from ``rng`` (an explore run's candidate
    stream), among which the intelligent arm picks the next test."""
    return target.random_tests(rng, n, space)

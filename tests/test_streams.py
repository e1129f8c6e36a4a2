"""Test streams (which tests each command draws from which random stream) and
tests to nodal loads (inference/streams.py, inference/loads.py)."""
from __future__ import annotations

import numpy as np
import pytest

from ti_tendon.errors import StudyError
from ti_tendon.inference import streams
from ti_tendon.inference.loads import nodal_loads


def test_infer_sequence_is_reproducible_and_prefix_stable(target_a):
    assert np.array_equal(streams.infer_sequence(target_a, "systematic", 4, seed=7),
                          target_a.systematic_tests()[:4])
    long = streams.infer_sequence(target_a, "random", 6, seed=3)
    assert np.array_equal(streams.infer_sequence(target_a, "random", 4, seed=3), long[:4])
    assert not np.array_equal(streams.infer_sequence(target_a, "random", 4, seed=4), long[:4])
    with pytest.raises(StudyError, match="only 9 systematic tests"):
        streams.infer_sequence(target_a, "systematic", 10, seed=0)


def test_each_command_keeps_its_uses_apart(target_a):
    """Within a command, one seed gives different tests to each use."""
    pairs = [(streams.infer_sequence(target_a, "random", 5, seed=0),
              streams.infer_heldout(target_a, 0, 5)),
             (streams.canonical_tests(target_a, "random", 5, seed=0),
              streams.canonical_heldout(target_a, 5, seed=0))]
    for a, b in pairs:
        assert not np.allclose(a, b)
    assert not np.allclose(streams.explore_heldout(target_a, 0, 5), pairs[0][0])
    assert len(streams.canonical_tests(target_a, "random")) == streams.DEFAULT_RANDOM_TESTS


def test_known_shared_stream_between_infer_and_canonical(target_a):
    """``SeedSequence(s).spawn(n)[k]`` does not depend on n, so infer's test
    sequence (spawn(3)[1]) is canonical's held-out stream (spawn(2)[1]) for the
    same seed (see the streams module docstring).  Pinned here so that a fix is
    a deliberate change of the canonical --group numbers."""
    assert np.array_equal(streams.infer_sequence(target_a, "random", 5, seed=0),
                          streams.canonical_heldout(target_a, 5, seed=0))


def test_held_out_without_random_tests(target_a):
    import dataclasses
    only_systematic = dataclasses.replace(target_a, random=None)
    assert streams.infer_heldout(only_systematic, 0, 5) is None
    assert np.array_equal(streams.canonical_heldout(only_systematic, 5),
                          target_a.systematic_tests())
    with pytest.raises(StudyError, match="declares no 'random' tests"):
        streams.canonical_tests(only_systematic, "random")


def test_loads_from_tests_are_one_rule(target_a, lattice_a):
    tests = streams.infer_heldout(target_a, 0, 3)
    loads = nodal_loads(tests, target_a.input_index, target_a.model.n_user_nodes)
    assert np.array_equal(target_a.loads(tests), loads)
    lat = lattice_a.loads(tests)
    assert np.array_equal(lat[:, lattice_a.input_index], tests)
    others = np.setdiff1d(np.arange(lattice_a.n_nodes), lattice_a.input_index)
    assert not lat[:, others].any()
    assert nodal_loads(tests[0], [2], 4).shape == (1, 4, 3)       # one test

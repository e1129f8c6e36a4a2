"""Tests to nodal loads: the one place a test (forces on the input nodes) is
spread onto a network's nodes."""
from __future__ import annotations

import numpy as np


def nodal_loads(tests, input_index, n_nodes: int) -> np.ndarray:
    """Loads (T, n_nodes, 3) N for tests (T, n_inputs, 3) N (or one test
    (n_inputs, 3)): test force k on node ``input_index[k]``, zero elsewhere."""
    input_index = np.asarray(input_index, int)
    tests = np.asarray(tests, float).reshape(-1, len(input_index), 3)
    out = np.zeros((tests.shape[0], n_nodes, 3))
    out[:, input_index] = tests
    return out

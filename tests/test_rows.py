"""The model's functions over a trace's rows against the model's scalar definitions."""

import numpy as np
import pytest

from common.model.dynamics import OmniParameters, gravity3, tip_position
from common.model.rows import gravity3_array, tip_positions

pytestmark = pytest.mark.unit


def _angles(n=2000, seed=3):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3.0, 3.0, size=(n, 3))
    q[:5] = [[0.0, 0.0, 0.0], [0.0, np.pi / 2, np.pi / 2], [0.0, -np.pi, np.pi], [1e-300, 1e-9, -1e-9],
             [0.0, 1e6, -1e6]]
    return q


def test_gravity3_array_is_gravity3_at_every_row():
    k = tuple(OmniParameters().k)
    q = _angles()
    rows = np.array([gravity3(k, float(b), float(c)) for _, b, c in q])
    got = gravity3_array(k, q)
    assert got.shape == (len(q), 3)
    assert np.all(got[:, 0] == 0.0)
    # numpy's cos and sin may come from its own vector code rather than libm: one ulp apart at most
    np.testing.assert_array_max_ulp(got, rows, maxulp=1)


def test_gravity3_array_of_no_rows_is_empty():
    assert gravity3_array(tuple(OmniParameters().k), np.zeros((0, 3))).shape == (0, 3)


def test_tip_positions_is_tip_position_at_every_row():
    q = _angles(500)
    flat = tip_positions(*q.T.tolist())
    assert flat == [v for row in q for v in tip_position(*map(float, row))]

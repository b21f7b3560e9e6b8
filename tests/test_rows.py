"""dbn._rows: per-row extremes through transposed chunks, against numpy's reductions."""

import numpy as np
import pytest

from dbn._rows import row_extremes, row_min_positive


@pytest.mark.parametrize("P", [1, 2, 8, 9, 19, 56, 190])
@pytest.mark.parametrize("N", [1, 3, 5000])
def test_row_extremes_and_min_positive_match_numpy(N, P):
    rng = np.random.default_rng(N * 1000 + P)
    a = rng.random((N, P)) * 10.0 ** rng.integers(-320, 5, (N, P))  # subnormals too
    a[rng.random((N, P)) < 0.5] = 0.0
    a[0] = 0.0  # a row without a positive entry
    hi, lo = row_extremes(a)
    np.testing.assert_array_equal(hi, a.max(axis=1))
    np.testing.assert_array_equal(lo, a.min(axis=1))
    signed = np.where(rng.random((N, P)) < 0.3, -np.inf, a)  # -inf as log factors hold
    hi, lo = row_extremes(signed, top=False)
    assert hi is None
    np.testing.assert_array_equal(lo, signed.min(axis=1))
    low, top = row_min_positive(a, top=True)
    want = np.where(a > 0, a, np.inf).min(axis=1)
    np.testing.assert_array_equal(low, np.where(np.isinf(want), 0.0, want))
    np.testing.assert_array_equal(top, a.max(axis=1))
    assert row_min_positive(a)[1] is None


def test_row_extremes_propagate_nan_like_numpy():
    a = np.arange(40.0).reshape(2, 20)
    a[1, 7] = np.nan
    hi, lo = row_extremes(a)
    np.testing.assert_array_equal(hi, a.max(axis=1))
    np.testing.assert_array_equal(lo, a.min(axis=1))

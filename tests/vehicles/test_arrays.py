"""The compiled array checks agree with numpy's on every case that matters: the first bad element, in order."""

import numpy as np
import pytest

from vehicles.arrays import all_finite, first_beyond, first_non_finite, strictly_increasing


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_first_non_finite_names_the_first_bad_element_in_row_major_order(bad):
    a = np.zeros((4, 3))
    assert first_non_finite(a) is None and all_finite(a)
    a[2, 1] = bad
    a[3, 0] = bad
    assert first_non_finite(a) == (2, 1)
    assert not all_finite(a)
    v = np.arange(5.0)
    v[3] = bad
    assert first_non_finite(v) == (3,)


def test_first_non_finite_takes_read_only_views_and_other_dtypes():
    buf = np.array([1.0, 2.0, np.nan]).tobytes()
    view = np.frombuffer(buf, dtype="<f8")  # read-only, as a decoded message's arrays are
    assert not view.flags.writeable
    assert first_non_finite(view) == (2,)
    assert all_finite(np.arange(3))  # integers are finite
    assert first_non_finite(np.zeros((0, 6))) is None


def test_strictly_increasing():
    assert strictly_increasing(np.array([0.0, 1.0, 2.5]))
    assert not strictly_increasing(np.array([0.0, 1.0, 1.0]))
    assert not strictly_increasing(np.array([0.0, 2.0, 1.0]))
    assert not strictly_increasing(np.array([0.0, np.nan, 2.0]))
    assert strictly_increasing(np.array([1.0]))


def test_first_beyond_limits_by_column():
    limits = np.array([1.0, 10.0])
    rows = np.array([[0.5, 9.0], [-1.0, -10.0], [0.0, 10.5], [2.0, 0.0]])
    assert first_beyond(rows, limits) == (2, 1)
    assert first_beyond(rows[:2], limits) is None
    with pytest.raises(ValueError):
        first_beyond(rows, np.array([1.0]))


def test_only_real_numbers_are_checked_and_increasing_is_one_dimensional():
    with pytest.raises(TypeError):
        all_finite(np.array(["1", "2"]))
    with pytest.raises(TypeError):
        first_non_finite(np.array([complex(1, np.inf)]))
    assert all_finite(np.array([True, False])) and all_finite(np.float32([1.0, 2.0]))
    with pytest.raises(ValueError):
        strictly_increasing(np.array([[0.0], [1.0]]))

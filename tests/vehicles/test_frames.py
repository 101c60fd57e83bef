"""A state moved on by its own velocity: a navigating follower's plan start, a bridge's stale state carried on."""

import numpy as np
import pytest

from vehicles.frames import moved_on, rzyx


def test_moved_on_moves_the_position_by_the_body_velocity_rotated_into_ned_and_nothing_else():
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = rng.normal(size=16) * [50, 50, 10, 0.5, 0.5, 3, 2, 1, 1, 0.1, 0.1, 0.1, 1, 1, 1, 1]
        before = x.copy()
        ahead = moved_on(x, 0.5)
        expected = x[0:3] + 0.5 * rzyx(x[3], x[4], x[5]) @ x[6:9]
        assert np.allclose(ahead[0:3], expected, rtol=0, atol=1e-12)
        assert np.array_equal(ahead[3:], x[3:]) and np.array_equal(x, before)  # a copy: the given state stays


def test_moved_on_refuses_a_state_without_a_velocity():
    with pytest.raises(ValueError, match="at least 9 numbers"):
        moved_on(np.zeros(6), 1.0)

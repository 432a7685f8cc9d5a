"""Action targets at offsets and gripper labels, on a hand-made episode."""

from __future__ import annotations

import numpy as np
import pytest

from rrlfd.data import GRIP_CLOSE, GRIP_OPEN, continuous_dims, early_closing, gripper_labels, offset_indices

# A 12-step episode: the expert commands open (+2) for t < 6 and close (-2) from t = 6; the observed
# grip_velocity lags the command by one step, so it reads -2 from t = 7.
COMMAND = np.array([2.0] * 6 + [-2.0] * 6)
OBSERVED = np.array([2.0] * 7 + [-2.0] * 5)


def test_offset_indices_clamp_at_the_last_step() -> None:
    indices = offset_indices(12, [0, 10, 20, 30])
    assert indices.shape == (12, 4) and indices.dtype == np.int64
    np.testing.assert_array_equal(indices[0], [0, 10, 11, 11])
    np.testing.assert_array_equal(indices[1], [1, 11, 11, 11])
    np.testing.assert_array_equal(indices[11], [11, 11, 11, 11])
    with pytest.raises(ValueError, match="non-negative"):
        offset_indices(5, [0, -1])


def test_labels_from_the_command_without_early_closing() -> None:
    labels = gripper_labels(COMMAND, [0, 3], early_closing_steps=None)
    assert labels.dtype == np.int64
    np.testing.assert_array_equal(labels[:, 0], [0] * 6 + [1] * 6)
    np.testing.assert_array_equal(labels[:, 1], [0] * 3 + [1] * 9)  # index min(t + 3, 11)


def test_labels_from_the_observed_state_lag_the_command() -> None:
    labels = gripper_labels(OBSERVED, [0], early_closing_steps=None)
    np.testing.assert_array_equal(labels[:, 0], [0] * 7 + [1] * 5)


def test_early_closing_switches_five_steps_early_per_offset_index() -> None:
    # grip[k] · grip[min(k + 5, 11)] < 0 for k = 2 ... 6, where the future value (-2) is used.
    np.testing.assert_array_equal(early_closing(OBSERVED), [2, 2] + [-2] * 10)
    labels = gripper_labels(OBSERVED, [0, 10])
    expected_offset_0 = [GRIP_OPEN] * 2 + [GRIP_CLOSE] * 10
    np.testing.assert_array_equal(labels[:, 0], expected_offset_0)
    np.testing.assert_array_equal(labels[:, 1], [GRIP_CLOSE] * 12)  # indices 10, 11, 11, ...: all closed


def test_early_closing_also_opens_early_and_respects_the_episode_end() -> None:
    grip = np.array([-2.0, -2.0, -2.0, 2.0, 2.0, 2.0, -2.0])
    # k = 0 sees k + 5 = 5 (+2): opens early; k = 1, 2 see 6 (-2): unchanged; k = 3 ... 5 see 6 (-2): close.
    np.testing.assert_array_equal(early_closing(grip), [2, -2, -2, -2, -2, -2, -2])
    # An in-progress command (small values) keeps its sign; 0 counts as open.
    labels = gripper_labels(np.array([0.0, -0.3, 0.4]), [0], early_closing_steps=None)
    np.testing.assert_array_equal(labels[:, 0], [0, 1, 0])


def test_continuous_dims_drop_the_gripper() -> None:
    np.testing.assert_array_equal(continuous_dims(4, 0), [1, 2, 3])
    np.testing.assert_array_equal(continuous_dims(3, None), [0, 1, 2])

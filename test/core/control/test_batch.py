"""controller_state's batching (core.control.batch), without ROS."""

import pytest

from pam_control.core.control.batch import StateBatch


def test_a_batch_holds_size_steps_each_at_its_offset_from_the_first():
    b = StateBatch(3)
    assert not b.add(5_000_000, (1.0,)) and not b.add(6_000_000, (2.0,))
    assert b.add(7_000_500, (3.0,))                      # full at the third
    assert b.take() == (5_000_000, [(0, (1.0,)), (1_000_000, (2.0,)), (2_000_500, (3.0,))])
    assert b.take() == (5_000_000, [])                   # taken: a new batch begins
    assert not b.add(9_000_000, (4.0,))
    assert b.take() == (9_000_000, [(0, (4.0,))])        # a partial batch (the run's end)


def test_a_batch_of_no_step_is_refused():
    with pytest.raises(ValueError, match='at least one step'):
        StateBatch(0)

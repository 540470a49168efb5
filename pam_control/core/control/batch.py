"""controller_state's batching, without ROS: the rule the node follows to put many control steps
in one message.

Each step's signals are kept with the step's stamp as an offset from the batch's first stamp;
``size`` steps make a batch (``node.state_batch``). A divergence or the end of the run takes the
partial batch. The node turns a batch into one trajectory_msgs/JointTrajectory: header.stamp the
first stamp, a point per step at header.stamp + time_from_start = the step's stamp.
"""

from __future__ import annotations

from collections.abc import Sequence


class StateBatch:
    """The steps of the controller_state message being filled."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f'a batch holds at least one step, got {size}')
        self.size = size
        self.t0_ns = 0
        self.rows: list[tuple[int, Sequence[float]]] = []

    def add(self, stamp_ns: int, signals: Sequence[float]) -> bool:
        """One step's signals, at its stamp [ns]. True when the batch is full."""
        if not self.rows:
            self.t0_ns = stamp_ns
        self.rows.append((stamp_ns - self.t0_ns, signals))
        return len(self.rows) >= self.size

    def take(self) -> tuple[int, list[tuple[int, Sequence[float]]]]:
        """The batch so far (its first stamp, and each step's offset and signals); a new one
        begins."""
        rows, self.rows = self.rows, []
        return self.t0_ns, rows

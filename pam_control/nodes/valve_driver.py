"""valve_driver: a valve board on a serial line, with plant_sim's contract, over ROS 2.

The same topics, parameters, checks and watchdog as plant_sim (docs/nodes.md), and so the same
controller on top; the joint is a board that speaks docs/protocol.md on ``node.port``
(:class:`pam_control.core.wire.driver.DriverLoop` with its
:class:`~pam_control.core.wire.driver.SerialBackend`). pam-fake-device is such a board, emulated.

Publishes ``joint_states`` (``pam_joint``: the position from the encoder's counts, the velocity
from their difference; no effort: a board measures no torque), ``valve_applied`` and
``valve_applied_stamped`` (the voltage the board reports applying), ``/diagnostics`` (1 Hz: the
line's faults, the link's state, the board's watchdog). Wall mode: one request and one reply per
publish period. Lockstep: the board in step mode (``pam-fake-device --step``) integrates one
control period per command, so the loop equals the offline run.
"""

from __future__ import annotations

from typing import Any

from pam_control.core.wire.driver import DriverLoop, SerialBackend, ValveBackend
from pam_control.core.errors import ConfigError
from pam_control.core.config.settings import DriverSettings
from pam_control.nodes.common.lifecycle import spin
from pam_control.nodes.common.parameters import usage
from pam_control.nodes.plant_sim import PlantSim


class ValveDriver(PlantSim):
    """plant_sim's adapter with :class:`DriverLoop`: the readings of a board in place of the
    simulated joint."""

    NODE_NAME = 'valve_driver'
    SETTINGS = DriverSettings
    DIAGNOSTIC = 'valve board'

    def __init__(self, backend: ValveBackend | None = None, **kwargs: Any) -> None:
        self._backend = backend
        super().__init__(**kwargs)

    def _make_loop(self) -> DriverLoop:
        s: DriverSettings = self.settings       # type: ignore[assignment]
        backend = self._backend
        if backend is None:
            if not s.port:
                raise ConfigError('node.port', 'the serial device of the valve board is required '
                                  '(e.g. -p node.port:=/dev/pam_valve)')
            backend = SerialBackend(s.port, s.baud)
        try:
            return DriverLoop(self.plant_cfg, s, backend, log=self.get_logger())
        except ValueError as e:
            raise ConfigError('node.counts_per_rev', str(e)) from None

    def hardware_id(self) -> str:
        """The board: its serial device (an injected backend: its class)."""
        return self.settings.port or type(self.loop.backend).__name__

    def _lockstep_start(self) -> None:
        lp: DriverLoop = self.loop          # type: ignore[assignment]
        if lp.reading is None and not lp.initial_reading(0.05):
            return                          # the board is not there yet: the timer retries
        super()._lockstep_start()


def _help() -> str:
    return usage('valve_driver', __doc__ or '')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control valve_driver``."""
    return spin(ValveDriver, args, _help)


if __name__ == '__main__':
    raise SystemExit(main())

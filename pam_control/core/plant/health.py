"""plant_sim's health rule: the diagnostic of one report window, a pure function of its figures
(the shape of every health rule: a window record and the node's settings in, level and message
out; core.control.health is the controller's)."""

from __future__ import annotations

from dataclasses import dataclass

from pam_control.core.config.settings import ERROR, OK, WARN, PlantSimSettings


@dataclass(frozen=True)
class PlantWindow:
    """What plant_sim saw since its last report, in plain numbers."""

    commanded: bool             #: a command has ever been applied
    watchdog_engaged: bool
    trips_window: int           #: watchdog trips since the last report
    trips_total: int
    received: int               #: commands that arrived in the window
    rejected: int               #: of them, rejected (too old or out of order)
    delay_p50: float            #: median loop delay [s] of the applied commands
    ignored_total: int          #: non-finite or malformed commands, ever
    period: float               #: the control period the delays are judged in [s]


def plant_health(w: PlantWindow, s: PlantSimSettings) -> tuple[int, str]:
    """plant_sim's diagnostic level and message for one report.

    The thresholds judge the typical sample, not the worst: on a loaded 2-core machine a healthy
    1 kHz loop has single commands as late as max_command_age and a few percent rejected in
    most seconds (docs/networking.md); a warning that is always on is soon ignored.
    """
    period = w.period
    if not w.commanded:
        return OK, 'waiting for the first command'
    if w.delay_p50 > s.delay_error_periods * period:
        return ERROR, (f'loop delay {1e3 * w.delay_p50:.1f} ms (median) > '
                       f'{s.delay_error_periods:g} control periods')
    if w.watchdog_engaged or w.trips_window:
        state = 'engaged' if w.watchdog_engaged else 'tripped'
        return WARN, (f'watchdog {state}: safe voltage applied ({w.trips_window} trips since '
                      f'the last report, {w.trips_total} in all)')
    if w.rejected > s.reject_warn_fraction * max(w.received, 1):
        return WARN, (f'{w.rejected} of {w.received} commands rejected (too old or out of '
                      'order)')
    if w.delay_p50 > s.delay_warn_periods * period:
        return WARN, (f'loop delay {1e3 * w.delay_p50:.1f} ms (median) > '
                      f'{s.delay_warn_periods:g} control periods')
    if w.ignored_total:
        return WARN, 'non-finite commands were ignored'
    return OK, 'running'

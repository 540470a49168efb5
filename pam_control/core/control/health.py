"""The controller's health rule: the diagnostic of one report window, a pure function of its
figures (the shape of every health rule: a window record and the node's settings in, level and
message out; core.plant.health is the plant's)."""

from __future__ import annotations

from dataclasses import dataclass

from pam_control.core.config.settings import ERROR, OK, WARN, ControllerNodeSettings


@dataclass(frozen=True)
class ControllerWindow:
    """What the controller saw since its last report, in plain numbers."""

    diverged: str | None        #: why the loop latched as diverged (None: it did not)
    latched: bool               #: the end-stop latch is engaged
    margin_min: float           #: the least margin to the recoverable region (1: not known)
    gap: str | None             #: the inputs missing now, and for how long (None: none)
    rejected_window: int        #: inputs not used in the window
    offset_max: float           #: the largest |stamp - this clock| [s]
    gaps_window: int            #: input gaps in the window
    drift: float                #: the estimates' largest distance from their centres
    stepped: bool               #: a step ran in the window
    active: bool = True         #: armed (lifecycle)
    clamped_window: int = 0     #: steps whose reference was clamped to the limits
    tracking_rms: float = 0.0   #: RMS of the tracking error over the window [rad]


def controller_health(w: ControllerWindow, s: ControllerNodeSettings) -> tuple[int, str]:
    """The controller's diagnostic level and message for one report window, the most serious
    finding first (a pure function of the window's figures)."""
    if w.diverged is not None:
        return ERROR, f'diverged: {w.diverged}'
    if w.latched:
        return ERROR, ('end-stop latch: the joint is still while the valve is saturated toward '
                       'the reference')
    if w.margin_min < 0.0:
        return ERROR, (f'outside the recoverable region (margin {w.margin_min:.3g}): no input '
                       'within u_M brings the state back for sure')
    if not w.active:
        return OK, 'inactive (disarmed): not commanding'
    if w.gap is not None:
        return WARN, f'input gap: {w.gap}'
    if w.rejected_window:
        return WARN, f'{w.rejected_window} inputs not used in the last second'
    if w.offset_max > s.clock_offset_warn:
        return WARN, (f'joint_states stamps differ from this clock by up to '
                      f'{1e3 * w.offset_max:.1f} ms: synchronise the clocks (chrony, PTP) or look '
                      'for a delay')
    if w.gaps_window:
        return WARN, f'{w.gaps_window} input gaps in the last second'
    if w.clamped_window:
        return WARN, (f'reference beyond the joint limits: clamped at {w.clamped_window} steps '
                      'in the last second')
    if w.margin_min < s.margin_warn:
        return WARN, f'near the edge of the recoverable region (margin {w.margin_min:.3g})'
    if w.tracking_rms > s.tracking_warn:
        return WARN, (f'tracking error {w.tracking_rms:.3g} rad RMS over the last second '
                      f'(node.tracking_warn {s.tracking_warn:g})')
    if w.drift > s.drift_warn:
        return WARN, f'estimate drift {w.drift:.3g}'
    if not w.stepped:
        return WARN, 'no joint_states in the last second'
    return OK, 'tracking'

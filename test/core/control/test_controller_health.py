"""The controller's health rule (core.control.health): the most serious finding first."""

from pam_control.core.config.settings import ERROR, OK, WARN, ControllerNodeSettings
from pam_control.core.control.health import ControllerWindow, controller_health


def test_health_order_is_most_serious_first():
    base = dict(diverged=None, latched=False, margin_min=1.0, gap=None, rejected_window=0,
                offset_max=0.0, gaps_window=0, drift=0.0, stepped=True)
    s = ControllerNodeSettings()

    def health(**kw):
        return controller_health(ControllerWindow(**{**base, **kw}), s)
    assert health() == (OK, 'tracking')
    assert health(stepped=False)[0] == WARN
    assert health(margin_min=-0.1, rejected_window=3)[0] == ERROR
    assert 'input gap' in health(gap='x', rejected_window=3)[1]
    assert health(diverged='x', latched=True) == (ERROR, 'diverged: x')
    assert health(active=False, rejected_window=3) == (OK, 'inactive (disarmed): not commanding')
    assert 'estimate drift 200' in health(drift=200.0)[1] and health(drift=2.0)[1] == 'tracking'
    assert 'tracking error 0.5 rad RMS' in health(tracking_rms=0.5)[1]

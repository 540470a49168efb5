"""The valve board on a serial line: the protocol, valve_driver's loop and its backends, the
emulated board, and the driver contract pam-check-driver checks.

The names other code imports from its modules, importable from the package too; each is
imported on first use (core.base.lazy_exports), so the subpackages have no import cycle.
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'contract': (
        'applied_check', 'Check', 'checker_check', 'delay_check', 'FAIL', 'Heard',
        'INCONCLUSIVE', 'lost', 'NOT_APPLICABLE', 'pair', 'PASS', 'rate_check',
        'rejected_check', 'Sent', 'settle', 'SKIPPED', 'verdict_of', 'watchdog_check',
    ),
    'device': (
        'DeviceServer', 'FAULTS', 'PtyLink', 'ValveBoard',
    ),
    'driver': (
        'DriverLoop', 'SerialBackend', 'ValveBackend',
    ),
})

"""The valve board on a serial line: the protocol, valve_driver's loop and its backends, the
emulated board, and the driver contract pam-check-driver checks.

What other code imports from its modules, from the package too (core.base.lazy_exports).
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

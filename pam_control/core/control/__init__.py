"""The controller: the paper's law (25)-(28), the recoverable region, the end-stop latch,
the joint's limits, the baselines, and the loop the node and the simulator drive.

What other code imports from its modules, from the package too (core.base.lazy_exports).
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'applied': (
        'AppliedInput',
    ),
    'baselines': (
        'PIDConfig', 'PIDController',
    ),
    'gaps': (
        'GapWatch',
    ),
    'batch': (
        'StateBatch',
    ),
    'control_loop': (
        'ControllerLoop', 'held_reference', 'JOINT', 'left_bounds', 'matched_reference',
        'StepResult',
    ),
    'controller': (
        'Adaptation', 'AdaptiveBacksteppingController', 'box', 'command', 'Compensation',
        'ControllerConfig', 'law', 'limit', 'make_law', 'margin_of', 'project', 'psi_sgn',
        'rates', 'Robust', 'SIGNAL_NAMES', 'Signals', 'StepGains',
    ),
    'latch': (
        'LatchDetector', 'longest_pinned', 'pinned',
    ),
    'limits': (
        'check_position_limits', 'joint_limits', 'JointLimits', 'reference_excursion',
        'ReferenceLimiter',
    ),
    'recoverable': (
        'margin', 'region', 'region_or_plane', 'safe_limit',
    ),
})

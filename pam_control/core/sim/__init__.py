"""The offline simulator and its metrics.

What other code imports from its modules, from the package too (core.base.lazy_exports).
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'metrics': (
        'compute_metrics', 'oscillation',
    ),
    'simulator': (
        'resolved_parameters', 'simulate',
    ),
})

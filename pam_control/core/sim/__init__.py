"""The offline simulator and its metrics.

The names other code imports from its modules, importable from the package too; each is
imported on first use (core.base.lazy_exports), so the subpackages have no import cycle.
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

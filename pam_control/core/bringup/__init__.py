"""Bring-up of a real muscle: the excitation and the identification.

The names other code imports from its modules, importable from the package too; each is
imported on first use (core.base.lazy_exports), so the subpackages have no import cycle.
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'excitation': (
        'Excitation', 'ExcitationConfig', 'FORMS',
    ),
    'identify': (
        'controller_parameters', 'fit', 'FitOptions', 'GainRule', 'IdentificationError',
        'phase_bound', 'refusal_hint', 'stop_operators', 'valve_input',
    ),
})

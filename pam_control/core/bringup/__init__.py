"""Bring-up of a real muscle: the excitation and the identification.

What other code imports from its modules, from the package too (core.base.lazy_exports).
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'excitation': (
        'Excitation', 'ExcitationConfig', 'ExcitationLoop', 'FORMS',
    ),
    'identify': (
        'controller_parameters', 'Fit', 'fit', 'FitOptions', 'GainRule', 'IdentificationError',
        'phase_bound', 'refusal_hint', 'stop_operators', 'valve_input',
    ),
})

"""The joint: the models (1)-(6) and (48), the rig's effects, the integrators, the reference,
and the loop plant_sim drives.

What other code imports from its modules, from the package too (core.base.lazy_exports).
"""

from pam_control.core.base import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    'integrators': (
        'rk4_step', 'rk4_step2',
    ),
    'model': (
        'derived_coefficients', 'disturbance_bound', 'DisturbanceConfig', 'LinearPlant',
        'LinearPlantConfig', 'make_disturbance', 'make_plant', 'PhysicalPlant', 'PlantConfig',
        'sat',
    ),
    'plant_loop': (
        'pace', 'PlantLoop',
    ),
    'reference': (
        'make_reference', 'ReferenceConfig', 'SinReference',
    ),
    'rig': (
        'dead_zone', 'Encoder', 'FrictionConfig', 'SensorConfig', 'ValveConfig', 'ValveLine',
    ),
    'windows': (
        'ReferenceWindows',
    ),
})

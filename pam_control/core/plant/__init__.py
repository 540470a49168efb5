"""The joint: the models (1)-(6) and (48), the rig's effects, the integrators, the reference,
and the loop plant_sim drives.

The names other code imports from its modules, importable from the package too; each is
imported on first use (core.base.lazy_exports), so the subpackages have no import cycle.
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
        'make_reference', 'ReferenceConfig',
    ),
    'rig': (
        'dead_zone', 'Encoder', 'FrictionConfig', 'SensorConfig', 'ValveConfig', 'ValveLine',
    ),
})

"""A scenario: plant, controller, reference, simulation and metric settings, loaded strictly.

Scenarios are YAML files. The named ones ship in ``pam_control/scenarios/`` (``case1_sin``,
``case1_exp``, ``case2_sin``, ``case2_exp``, ``physical_sin``, ``physical_step``, the DMSP-10
joint's ``dmsp10_*`` and, on a realistic rig, ``rig_sin``, ``rig_step``); a file may say
``extends: NAME`` (a shipped name or a path relative to the file) and override any key.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from pam_control.core.control.controller import ControllerConfig
from pam_control.core.errors import ConfigError
from pam_control.core.bringup.excitation import ExcitationConfig
from pam_control.core.control.limits import JointLimits, joint_limits, reference_excursion
from pam_control.core.plant.model import PlantConfig, derived_coefficients
from pam_control.core.params import build, deep_merge, param, set_dotted, to_dict
from pam_control.core.plant.reference import ReferenceConfig


@dataclass(frozen=True)
class SimConfig:
    """Offline simulation settings."""

    duration: float = param(20.0, description='simulated time', unit='s', low=0.0,
                            low_open=True)
    control_rate: float = param(1000.0, description='controller sampling rate (zero-order hold '
                                                    'on u between samples)',
                                unit='Hz', low=0.0, low_open=True)
    substeps: int = param(1, description='RK4 plant steps per control period', low=1)
    mode: str = param('sampled', description='sampled: controller at control_rate with ZOH; '
                                             'continuous: controller inside the integrator',
                      choices=('sampled', 'continuous'))
    continuous_step: float = param(1e-3, description='RK4 step of the continuous mode',
                                   unit='s', low=0.0, low_open=True)
    state_bound: float = param(50.0, description='|x1| or |x2| beyond this counts as diverged',
                               low=0.0, low_open=True)
    signal_bound: float = param(1e6, description='|v|, |r1|, |r2| or an estimate beyond this '
                                                 'counts as diverged', low=0.0, low_open=True)
    noise_x1: float = param(0.0, description='sampled mode: std of white Gaussian noise on the '
                                             'measured x1 the controller gets', unit='rad',
                            low=0.0)
    noise_x2: float = param(0.0, description='sampled mode: std of the noise on the measured x2',
                            unit='rad/s', low=0.0)
    noise_seed: int = param(0, description='seed of the measurement noise', low=0)
    measurement_delay: float = param(0.0, description='sampled mode: the controller gets the '
                                                      'measurement this much late (rounded to '
                                                      'whole control periods)', unit='s',
                                     low=0.0, high=1.0)
    change_at: float = param(math.inf, description='sampled mode: time at which the plant '
                                                   'parameters change to ``change``; inf = never',
                             unit='s', low=0.0, allow_inf=True)
    applied_input: str = param('valve_applied', description='the u of delta_u (14) the '
                                                            'controller gets: valve_applied '
                                                            "(the valve's applied voltage) or "
                                                            'command (the last command clipped '
                                                            'at the known u_M, as '
                                                            'node.applied_input: command)',
                               choices=('valve_applied', 'command'))
    change: str = param('', description='the plant change: space-separated dotted overrides of '
                                        'plant.* keys, e.g. "plant.linear.d2=1.3 '
                                        'plant.linear.b0=1.6"')


@dataclass(frozen=True)
class MetricsConfig:
    """How the metrics of a run are computed."""

    t_start: float = param(10.0, description='metrics of the error use t >= t_start', unit='s',
                           low=0.0)
    settle_band: float = param(0.05, description='settling time: last entry into '
                                                 '|e| <= settle_band', unit='rad', low=0.0,
                               low_open=True)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one closed-loop run."""

    plant: PlantConfig = param(description='the plant')
    reference: ReferenceConfig = param(description='the reference y_r')
    controller: ControllerConfig = param(ControllerConfig(), description='the controller')
    sim: SimConfig = param(SimConfig(), description='offline simulation settings')
    metrics: MetricsConfig = param(MetricsConfig(), description='metric settings')
    limits: JointLimits = param(JointLimits(), description="the joint's range of motion: the "
                                                          'reference is clamped to it '
                                                          '(core.control.limits)')
    excitation: ExcitationConfig = param(ExcitationConfig(), description='the excitation '
                                                                     'experiment (pam-run '
                                                                     '--excite, the excitation '
                                                                     'node)')
    name: str = param('', description='scenario name')
    description: str = param('', description='one line on what the scenario is')

    def validate(self, path: str) -> None:
        """The eq9 b0 exists only for the physical plant."""
        if self.controller.b0_source == 'eq9' and self.plant.model != 'physical':
            raise ConfigError('controller.b0_source', '"eq9" needs plant.model: physical')


SCENARIO_DIR = 'scenarios'


class YamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-4 as a float (YAML 1.2; PyYAML's 1.1 rule wants 1.0e-4)."""


YamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$'),
    list('-+0123456789.'))


def yaml_load(text: str) -> Any:
    """Parse YAML text with :class:`YamlLoader`."""
    return yaml.load(text, Loader=YamlLoader)  # noqa: S506 - a SafeLoader subclass


#: what a node, the launch file and pam-run run when no scenario is given
DEFAULT_SCENARIO = 'case1_sin'


def scenario_names() -> list[str]:
    """Names of the shipped, runnable scenarios."""
    root = resources.files('pam_control') / SCENARIO_DIR
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith('.yaml'))


def _parse_file(path: Path) -> Any:
    """A YAML file's content; a file that cannot be read or parsed is a ConfigError. Parsed
    once while the file is unchanged (a sweep loads its scenario a thousand times): a copy of
    the parse, which the caller may change."""
    try:
        st = path.stat()
        return copy.deepcopy(_parsed(path, st.st_mtime_ns, st.st_size))
    except OSError as exc:
        raise ConfigError(str(path), f'cannot read: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f'invalid YAML: {exc}') from exc


@functools.lru_cache(maxsize=256)
def _parsed(path: Path, mtime_ns: int, size: int) -> Any:
    return yaml_load(path.read_text())


def _read_yaml(path: Path) -> dict[str, Any]:
    data = _parse_file(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(str(path), 'a scenario file must hold a mapping')
    return data


def _locate(spec: str, base: Path | None) -> Path:
    if spec.endswith(('.yaml', '.yml')):
        p = Path(spec)
        if not p.is_absolute() and base is not None and not p.exists():
            p = base / p
        return p
    p = Path(str(resources.files('pam_control') / SCENARIO_DIR / f'{spec}.yaml'))
    if not p.exists():
        raise ConfigError('scenario', f'unknown scenario {spec!r}; known: '
                                      f'{", ".join(scenario_names())}')
    return p


def load_dict(spec: str, _base: Path | None = None,
              _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a scenario (name or YAML path) into a plain dict, with ``extends`` resolved."""
    path = _locate(spec, _base).resolve()
    if path in _seen:
        raise ConfigError('extends', f'cycle through {path}')
    data = _read_yaml(path)
    data.setdefault('name', path.stem)
    parent = data.pop('extends', None)
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigError('extends', f'expected a scenario name or path, got {parent!r}')
        data = deep_merge(load_dict(parent, path.parent, _seen + (path,)), data)
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` (value in YAML syntax, so 5, 5.0, true, [1, 2] all work)."""
    if '=' not in text:
        raise ConfigError(text, 'an override must read key=value')
    key, raw = text.split('=', 1)
    try:
        value = copy.deepcopy(_value(raw))        # parsed once (a sweep's draws repeat them)
    except yaml.YAMLError as exc:
        raise ConfigError(key, f'cannot parse value {raw!r}: {exc}') from exc
    return key.strip(), value


@functools.lru_cache(maxsize=4096)
def _value(raw: str) -> Any:
    return yaml_load(raw)


#: Named readings of what Section V leaves open, as overrides on top of any scenario.
VARIANTS: dict[str, tuple[str, tuple[str, ...]]] = {
    'theta_hat_1': ('Section V\'s "theta_hat(0) = 1" read as the initial estimates of d1 and '
                    'd2 (theta = [d1, d2]): d1_hat(0) = d2_hat(0) = 1 instead of the leakage '
                    'centres d10, d20',
                    ('controller.initial.d1_hat=1.0', 'controller.initial.d2_hat=1.0')),
    'remedy': ('the saturation remedy (not in the paper): a safety filter on v that keeps the '
               'state inside the recoverable region of (48) (docs/saturation.md, remedy); needs '
               'controller.saturation.u_M, which the paper scenarios set',
               ('controller.saturation.remedy=filter',)),
}


def variant_overrides(names: list[str] | tuple[str, ...]) -> list[str]:
    """The overrides of the named variants, in order.

    Raises:
        ConfigError: an unknown variant name.
    """
    out: list[str] = []
    for name in names:
        if name not in VARIANTS:
            raise ConfigError('variant', f'{name!r} is not one of {", ".join(VARIANTS)}')
        out += VARIANTS[name][1]
    return out


def params_file_overrides(path: str | Path, node: str = 'adaptive_controller') -> list[str]:
    """The parameters a ROS 2 params file gives node ``node``, as ``key=value`` overrides
    (what pam-identify writes, for pam-sim; the ROS nodes read the file themselves).

    Sections apply in the file's order: ``/**``, ``/**/NODE``, ``NODE`` and ``/NODE``.

    Raises:
        ConfigError: a file that cannot be read or is not a params file.
    """
    p = Path(path)
    data = _parse_file(p)
    if not isinstance(data, dict):
        raise ConfigError(str(p), 'a params file holds a mapping of node names')
    out: list[str] = []
    for key, section in data.items():
        if str(key) not in ('/**', f'/**/{node}', node, f'/{node}'):
            continue
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise ConfigError(f'{p}: {key}', 'a node section needs a ros__parameters mapping')
        for name, value in _flatten(params):
            out.append(f'{name}={yaml.safe_dump(value, default_flow_style=True).strip()}'
                       .replace('\n...', ''))
    return out


def _flatten(d: dict[str, Any], prefix: str = '') -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out += _flatten(v, f'{key}.')
        else:
            out.append((key, v))
    return out


def load_scenario(spec: str | dict[str, Any], overrides: list[str] | tuple[str, ...] = ()
                  ) -> Scenario:
    """Load and validate a scenario.

    Args:
        spec: a shipped name, a YAML path, or an already loaded dict.
        overrides: ``key=value`` strings applied on top (dotted keys).

    Returns:
        The validated scenario.

    Raises:
        ConfigError: naming the offending key.
    """
    data = dict(spec) if isinstance(spec, dict) else load_dict(spec)
    for text in overrides:
        key, value = parse_override(text)
        set_dotted(data, key, value)
    sc = build(Scenario, data)
    changed_plant(sc)           # a bad sim.change fails here, at load, not mid-run
    exc = data.get('excitation')
    if not (isinstance(exc, dict) and 'position_limit' in exc):
        # the excitation's |x1| limit defaults from the joint's limits
        (lo, hi), _ = joint_limits(sc)
        m = min(-lo, hi)
        if m != math.inf and m > 0.0:
            sc = dataclasses.replace(sc, excitation=dataclasses.replace(sc.excitation,
                                                                       position_limit=m))
    return sc


def changed_plant(sc: Scenario) -> PlantConfig | None:
    """The plant after ``sim.change`` (None when there is no change).

    Raises:
        ConfigError: a change key outside plant.*, or a changed plant that does not validate.
    """
    if not sc.sim.change.strip():
        return None
    data = to_dict(sc.plant)
    for text in sc.sim.change.split():
        key, value = parse_override(text)
        if not key.startswith('plant.'):
            raise ConfigError('sim.change', f'{key!r}: only plant.* parameters can change')
        set_dotted(data, key[len('plant.'):], value)
    try:
        return build(PlantConfig, data, 'plant')
    except ConfigError as exc:
        raise ConfigError('sim.change', str(exc)) from exc


def resolve_b0(sc: Scenario, controller: ControllerConfig | None = None) -> float:
    """The b0 the controller is told: ``controller.b0`` (``sc.controller`` unless given), or the
    plant's by ``b0_source``.

    Raises:
        ConfigError: "eq9" on a linear plant, or a physical b0 that is not > 0.
    """
    c = sc.controller if controller is None else controller
    if c.b0_source == 'value':
        return c.b0
    if sc.plant.model == 'linear':
        if c.b0_source == 'eq9':
            raise ConfigError('controller.b0_source', '"eq9" needs plant.model: physical')
        assert sc.plant.linear is not None
        return sc.plant.linear.b0
    assert sc.plant.physical is not None
    out = derived_coefficients(sc.plant.physical, 'eq3' if c.b0_source == 'plant' else 'eq9').b0
    if not (out > 0.0 and math.isfinite(out)):
        raise ConfigError('controller.b0_source', f'the physical parameters give b0 = {out}; '
                                                  'it must be > 0')
    return out


def limit_warning(sc: Scenario, duration: float | None = None,
                  position: tuple[float, float] | None = None,
                  velocity: float | None = None, scan: Any = None) -> str | None:
    """What to warn before a run whose reference leaves the joint's limits (``sc``'s, or the
    ``position``, ``velocity`` given), over ``duration`` (default ``sim.duration``); None
    when it stays inside. ``scan``: the compiled scan (compiled.excursion_scan), None: pure."""
    (lo, hi), vl = joint_limits(sc)
    pos = (lo, hi) if position is None else position
    vel = vl if velocity is None else velocity
    if pos == (-math.inf, math.inf) and vel == math.inf:
        return None
    where = reference_excursion(sc.reference, sc.sim.duration if duration is None else duration,
                                pos, vel, scan=scan)
    if where is None:
        return None
    return (f'{where}: the controller clamps it to the limits, and the joint will not follow '
            'the reference there (limits.position, limits.velocity; node.position_limits, '
            'node.velocity_limit)')

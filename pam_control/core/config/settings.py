"""Settings of the three nodes that are not part of a scenario (rates, timeouts, safety).

Declared once here with their metadata; the nodes declare them as ROS parameters from it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from pam_control.core.errors import ConfigError
from pam_control.core.control.limits import check_position_limits
from pam_control.core.params import param

_INF = math.inf

#: message types of the loop's topics (rosbags names), by the names the nodes use: the
#: recorder's default list, and how a bag's topics are recognised
LOOP_TOPICS: dict[str, str] = {
    'joint_states': 'sensor_msgs/msg/JointState',
    'controller_state': 'trajectory_msgs/msg/JointTrajectory',
    'valve_command': 'std_msgs/msg/Float64',
    'valve_command_stamped': 'sensor_msgs/msg/JointState',
    'valve_applied': 'std_msgs/msg/Float64',
    'valve_applied_stamped': 'sensor_msgs/msg/JointState',
    'reference': 'trajectory_msgs/msg/JointTrajectory',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
}


def _loop_qos(topics: str) -> str:
    """The ``loop_qos`` parameter of a node, for the streams it names (docs/networking.md)."""
    return param('control', description=f'wall mode: QoS of {topics}: control (best effort, '
                                        'keep last 5: nothing old is queued or resent) or '
                                        'reliable (keep last 1000: every sample, but a lost '
                                        'packet holds back all behind it); lockstep is always '
                                        'reliable', choices=('control', 'reliable'),
                 read_only=True)


@dataclass(frozen=True)
class PlantSimSettings:
    """plant_sim: timing, watchdog and safe state."""

    mode: str = param('wall', description='wall: fixed physics step against the wall clock; '
                                          'lockstep: publish /clock and advance one control '
                                          'period per received command',
                      choices=('wall', 'lockstep'), read_only=True)
    physics_rate: float = param(1000.0, description='wall mode: integration rate', unit='Hz',
                                low=1.0, high=100_000.0, read_only=True)
    publish_rate: float = param(1000.0, description='wall mode: joint_states rate (a divisor '
                                                    'of physics_rate)', unit='Hz', low=1.0,
                                high=100_000.0, read_only=True)
    control_rate: float = param(1000.0, description='lockstep: control period = 1/rate',
                                unit='Hz', low=1.0, high=100_000.0, read_only=True)
    substeps: int = param(1, description='lockstep: RK4 steps per control period', low=1,
                          read_only=True)
    watchdog_timeout: float = param(0.5, description='no command for this long: apply '
                                                      'safe_voltage (P1 = P2 = P0) and report',
                                    unit='s', low=0.001, high=10.0)
    lockstep_timeout: float = param(2.0, description='lockstep: longest wait (wall time) for '
                                                     'the command of a step, then the safe '
                                                     'voltage (a stalled simulation is not a '
                                                     'safety event: longer than the wall '
                                                     'watchdog, so a loaded machine keeps the '
                                                     'run deterministic)', unit='s',
                                    low=0.001, high=60.0)
    safe_voltage: float = param(0.0, description='u applied when the watchdog engages',
                                unit='V', low=-100.0, high=100.0)
    startup_timeout: float = param(30.0, description='longest wait for peers before the first '
                                                     'step (lockstep; wall mode with '
                                                     'wall_wait_subscribers)',
                                   unit='s', low=0.0, high=600.0, read_only=True)
    wall_wait_subscribers: int = param(0, description='wall mode: joint_states subscribers to '
                                                      'wait for (at most startup_timeout) '
                                                      'before the first sample, so a recorder '
                                                      'gets it; 0 = start at once, as a valve '
                                                      'driver does', low=0, high=100,
                                       read_only=True)
    hold_until_command: bool = param(True, description='wall mode: the joint rests at x0 '
                                                       '(sim time stopped, joint_states still '
                                                       'published) until the first accepted '
                                                       'command, as a rig is at rest until its '
                                                       'controller starts; so the nodes can '
                                                       'start in any order, seconds apart. '
                                                       'false: integrate from the start at '
                                                       'safe_voltage', read_only=True)
    wait_for_subscribers: int = param(1, description='lockstep: joint_states subscribers to '
                                                     'wait for before the first step (the '
                                                     'controller, plus a recorder)',
                                      low=1, high=100, read_only=True)
    stats_file: str = param('', description='if set, a JSON file written at shutdown with the '
                                            'loop statistics (samples, commands, lost, '
                                            'latency percentiles)', read_only=True)
    duration: float = param(0.0, description='simulated time after which the plant stops '
                                             'stepping (0: run until shut down)', unit='s',
                            low=0.0)
    loop_qos: str = _loop_qos('joint_states, valve_applied and the commands')
    command_input: str = param('stamped', description='stamped: valve_command_stamped '
                                                      '(sensor_msgs/JointState, the stamp of '
                                                      'the joint state it answers: old ones are '
                                                      'rejected); plain: valve_command '
                                                      '(std_msgs/Float64, no age check)',
                               choices=('stamped', 'plain'), read_only=True)
    max_command_age: float = param(0.0, description='a stamped command whose joint state is '
                                                    'older than this when it arrives is '
                                                    'rejected and counted; 0: 5 publish '
                                                    'periods (wall), the awaited step only '
                                                    '(lockstep)', unit='s', low=0.0, high=10.0)
    delay_warn_periods: float = param(3.0, description='WARN when the median loop delay of a '
                                                       'report (stamp of the joint state to the '
                                                       'command applied) exceeds this many '
                                                       'publish periods',
                                      low=0.0, low_open=True)
    delay_error_periods: float = param(10.0, description='ERROR when the median loop delay of a '
                                                         'report exceeds this many publish '
                                                         'periods', low=0.0, low_open=True)
    reject_warn_fraction: float = param(0.1, description='WARN when more than this share of '
                                                         "a report's commands was rejected "
                                                         '(too old or out of order)',
                                        low=0.0, high=1.0)


@dataclass(frozen=True)
class DriverSettings(PlantSimSettings):
    """valve_driver: plant_sim's contract (its settings above; ``physics_rate`` and
    ``substeps`` are the board's there, unused), and the line to the board (core.wire.driver)."""

    port: str = param('', description='the serial device of the valve board (a udev symlink '
                                      'such as /dev/pam_valve, or the link pam-fake-device '
                                      'prints)', read_only=True)
    baud: int = param(921600, description='the line rate: 921600 keeps one request and its '
                                          'reply within half a 1 kHz period (docs/protocol.md; a '
                                          'USB CDC board ignores it)', low=9600, high=12_000_000,
                      read_only=True)
    counts_per_rev: int = param(0, description="the encoder's counts per revolution (0: the "
                                               "scenario's plant.sensor.counts_per_rev)",
                                low=0, read_only=True)
    reply_timeout: float = param(0.02, description='no valid reply for this long: ERROR, and '
                                                   'the safe voltage is sent until a reply and '
                                                   'then a fresh command come', unit='s',
                                 low=0.001, high=10.0, read_only=True)
    exchange_timeout: float = param(0.0, description='how long one request waits for its reply '
                                                     '(0: 0.8 publish periods; lockstep: '
                                                     'lockstep_timeout)', unit='s', low=0.0,
                                    high=10.0, read_only=True)
    device_watchdog_timeout: float = param(0.05, description='configured into the board: its '
                                                             'own watchdog applies safe_voltage '
                                                             'when no valid SET_VOLTAGE came '
                                                             'for this long', unit='s',
                                           low=0.001, high=10.0, read_only=True)
    reconnect_interval: float = param(0.2, description='a line that is down is reopened at '
                                                       'most this often', unit='s', low=0.01,
                                      high=60.0, read_only=True)


@dataclass(frozen=True)
class ControllerNodeSettings:
    """adaptive_controller: input checks, dt clamp, divergence and safe command."""

    sync: str = param('latest', description='latest: use the latest reference and applied '
                                            'voltage; lockstep: wait for the reference with the '
                                            "joint state's stamp and the applied voltage of the "
                                            'last step (deterministic)',
                      choices=('latest', 'lockstep'), read_only=True)
    dt_min: float = param(1e-5, description='dt from stamps is clamped to [dt_min, dt_max]',
                          unit='s', low=1e-9, high=1.0)
    dt_max: float = param(0.05, description='dt from stamps is clamped to [dt_min, dt_max]',
                          unit='s', low=1e-6, high=10.0)
    stale_timeout: float = param(0.5, description='a JointState older than this is not used',
                                 unit='s', low=1e-3, high=60.0)
    state_bound: float = param(50.0, description='|x1| or |x2| beyond this: diverged, ERROR, '
                                                 'command safe_voltage', low=0.0, low_open=True)
    signal_bound: float = param(1e6, description='|r1|, |r2| or |v| beyond this: diverged',
                                low=0.0, low_open=True)
    safe_voltage: float = param(0.0, description='command sent once diverged', unit='V',
                                low=-100.0, high=100.0)
    state_batch: int = param(10, description='control steps per controller_state message (every '
                                             'step is published; batching saves a publish per '
                                             'step); 1 = one message per step', low=1,
                             high=1000, read_only=True)
    plain_command: bool = param(True, description='also publish valve_command '
                                                  '(std_msgs/Float64) beside '
                                                  'valve_command_stamped, for drivers that '
                                                  'take a bare number', read_only=True)
    gap_periods: float = param(5.0, description='an input gap: joint_states stamps more than '
                                                'this many control periods apart; across it '
                                                '(14) and (28) are not integrated, and delta_u '
                                                'is taken as 0 for as many steps after it',
                               low=1.0, high=1e6)
    clock_offset_warn: float = param(0.05, description='WARN when joint_states stamps differ '
                                                       "from this node's clock by more than "
                                                       'this (unsynchronised machines)',
                                     unit='s', low=0.0, low_open=True)
    loop_qos: str = _loop_qos('joint_states, valve_applied and the commands')
    state_file: str = param('', description='if set, the estimates d1_hat, d2_hat, D_hat are '
                                            'written to this JSON file every second and at '
                                            'shutdown (atomically: write, then rename)',
                            read_only=True)
    warm_start: bool = param(False, description='start from the estimates in state_file (when '
                                                'it exists and holds finite values) instead of '
                                                'controller.initial', read_only=True)
    drift_warn: float = param(100.0, description='WARN when an estimate is farther than this '
                                                 'from its leakage centre', low=0.0,
                              low_open=True)
    tracking_warn: float = param(0.3, description='WARN when the tracking error e = x1 - y_r '
                                                  'has more than this RMS over a report '
                                                  'window (1 s). 0.3: twice the worst window '
                                                  "of the physical joints' healthy loops "
                                                  '(benchmarks/tracking_windows.py)',
                                 unit='rad', low=0.0, low_open=True, allow_inf=True)
    margin_warn: float = param(0.2, description='WARN when the margin to the recoverable '
                                                'region (controller.saturation) falls below '
                                                'this; below 0 is ERROR', low=0.0, high=1.0)
    unrecoverable_action: str = param('report', description='once the state has left the '
                                                            'recoverable region: report '
                                                            '(ERROR on /diagnostics, keep '
                                                            'controlling) or safe_voltage '
                                                            '(latch as diverged and command '
                                                            'safe_voltage)',
                                      choices=('report', 'safe_voltage'))
    latch_timeout: float = param(1.0, description='end-stop latch (core.control.latch): the joint '
                                                  'still (|x2| < latch_velocity) while the valve '
                                                  'is saturated toward the unreached reference '
                                                  'for this long: ERROR on /diagnostics and the '
                                                  'latch_action; 0 = off', unit='s', low=0.0,
                                 high=600.0)
    latch_action: str = param('report', description='when the latch engages: report (ERROR, '
                                                     'keep controlling; clears when the joint '
                                                     'moves) or safe_voltage (command '
                                                     'safe_voltage from then on, as diverged)',
                              choices=('report', 'safe_voltage'))
    latch_velocity: float = param(0.05, description='end-stop latch: |x2| below this is still',
                                  unit='rad/s', low=0.0, low_open=True)
    latch_error: float = param(0.02, description='end-stop latch: |y_r - x1| above this is '
                                                 'not reached', unit='rad', low=0.0)
    position_limits: tuple[float, float] = param(
        (-_INF, _INF), description='[lower, upper]: a reference beyond them is clamped (WARN '
                                   'once per excursion, counted on /diagnostics); a reset '
                                   'is refused while the joint is beyond them. Default: the '
                                   "scenario's limits (core.control.limits)",
        unit='rad', allow_inf='both')
    velocity_limit: float = param(_INF, description='|y_r_dot| beyond this is clamped; a reset '
                                                    'is refused while |x2| is beyond it',
                                  unit='rad/s', low=0.0, low_open=True, allow_inf=True)
    joint: str = param('pam_joint', description='the joint this controller reads out of '
                                                'joint_states (a multi-joint message, as '
                                                "ros2_control's joint_state_broadcaster "
                                                'publishes, is fine) and names in its commands',
                       read_only=True)
    autostart: bool = param(True, description='configure and activate at start (lifecycle): '
                                              'commands at once, as an unmanaged node. false: '
                                              'wait unconfigured for ros2 lifecycle set',
                            read_only=True)
    command_output: str = param('pam_control', description='where the command goes. '
                                                          'pam_control: valve_command_stamped '
                                                          '(and valve_command, plain_command); '
                                                          'forward_command_controller: '
                                                          'std_msgs/Float64MultiArray [v] on '
                                                          'forward_command_topic (ros2_control); '
                                                          'both',
                                choices=('pam_control', 'forward_command_controller', 'both'),
                                read_only=True)
    forward_command_topic: str = param('/valve_controller/commands',
                                       description="the forward_command_controller's commands "
                                                   'topic (reliable, as it subscribes)',
                                       read_only=True)
    applied_input: str = param('valve_applied', description='the u of delta_u (14). '
                                                            'valve_applied: what the driver '
                                                            'reports it applied; command: no '
                                                            'report (ros2_control): the last '
                                                            'command clipped at the known '
                                                            'controller.saturation.u_M (inf: '
                                                            'delta_u = 0)',
                               choices=('valve_applied', 'command'), read_only=True)
    unbounded_command: bool = param(False, description='command_output '
                                                       'forward_command_controller or both: '
                                                       'allow controller.v_limit inf. false: '
                                                       'such a configuration is refused, as a '
                                                       'hardware interface may pass any '
                                                       'number to the valve',
                                    read_only=True)

    def validate(self, path: str) -> None:
        check_position_limits(self.position_limits, f'{path}.position_limits')
        if not self.joint:
            raise ConfigError(f'{path}.joint', 'the joint name must not be empty')

    def check_command_bound(self, v_limit: float, u_M: float) -> None:
        """A command that goes to ros2_control is bounded: its hardware interface may pass
        any number to the valve (-48.8 V was seen with no valve closing the loop). So with
        command_output forward_command_controller or both, controller.v_limit must be finite,
        unless unbounded_command says otherwise. pam_control's own topics go to a driver that
        bounds the command itself: plant_sim and valve_driver's board saturate it at u_M."""
        if self.command_output != 'pam_control' and math.isinf(v_limit) \
                and not self.unbounded_command:
            hint = (f' (controller.saturation.u_M, the bound the controller knows, is {u_M:g} V)'
                    if math.isfinite(u_M) else '')
            raise ConfigError('controller.v_limit', f'inf, with node.command_output '
                              f'{self.command_output}: the command to ros2_control would be '
                              "unbounded. Set it to the valve input's range in V"
                              f'{hint}, or node.unbounded_command: true')


@dataclass(frozen=True)
class ReferenceNodeSettings:
    """reference: windows of y_r samples, ``rate`` messages per second of wall or sim time."""

    loop_qos: str = _loop_qos('reference')

    rate: float = param(100.0, description='messages per second (wall clock or sim time); each '
                                           'carries a window of samples',
                        unit='Hz', low=0.1, high=100_000.0, read_only=True)
    points: int = param(12, description='samples per message, point_period apart from the '
                                        "message's stamp; points * point_period should cover "
                                        '1 / rate so a window is always current',
                        low=1, high=10_000, read_only=True)
    start: str = param('first_command', description='wall mode: when t = 0 of y_r is. '
                                                    "first_command: at the loop's first "
                                                    'command (the stamp it answers), the '
                                                    "moment plant_sim's joint leaves x0; "
                                                    'y_r(0) is published until then. now: at '
                                                    "this node's start",
                       choices=('first_command', 'now'), read_only=True)
    point_period: float = param(0.001, description='time between the samples of a window (the '
                                                   'control period, for exact samples at each '
                                                   'step)', unit='s', low=1e-6, high=10.0,
                                read_only=True)
    position_limits: tuple[float, float] = param(
        (-_INF, _INF), description='[lower, upper]: samples of y_r beyond them are published '
                                   'clamped (WARN once per excursion, counted on '
                                   "/diagnostics). Default: the scenario's limits",
        unit='rad', allow_inf='both')
    velocity_limit: float = param(_INF, description='|y_r_dot| beyond this is clamped',
                                  unit='rad/s', low=0.0, low_open=True, allow_inf=True)

    def validate(self, path: str) -> None:
        check_position_limits(self.position_limits, f'{path}.position_limits')


@dataclass(frozen=True)
class ExcitationNodeSettings:
    """excitation: what it publishes (the signal itself is excitation.*)."""

    loop_qos: str = _loop_qos('joint_states and the commands')
    plain_command: bool = param(True, description='also publish valve_command '
                                                  '(std_msgs/Float64) beside '
                                                  'valve_command_stamped', read_only=True)
    autostart: bool = param(True, description='configure and activate at start (lifecycle): '
                                              'the experiment runs at once. false: wait '
                                              'unconfigured for ros2 lifecycle set',
                            read_only=True)


#: diagnostic levels, as diagnostic_msgs/DiagnosticStatus numbers them
OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class RecorderSettings:
    """recorder: the bag, the topics and how it subscribes (all read-only: fixed for a bag)."""

    output: str = param('', description='bag directory to create (never overwritten); required',
                        read_only=True)
    topics: tuple[str, ...] = param(tuple(LOOP_TOPICS),
                                    description='topics to record, resolved through the node '
                                                '(namespace, remapping) and stored fully '
                                                'qualified', read_only=True)
    storage: str = param('mcap', description='mcap (default, as Jazzy ros2 bag) or sqlite3',
                         choices=('mcap', 'sqlite3'), read_only=True)
    flush_period: float = param(1.0, description='seconds between flushes (what a SIGKILL may '
                                                 'lose)', unit='s', low=0.0, low_open=True,
                                read_only=True)
    custom_data: str = param('{}', description='JSON object of strings stored in metadata.yaml '
                                               '(custom_data)', read_only=True)
    qos: str = param('auto', description="subscriptions: auto (the publisher's reliability "
                                         'when one is known, else best effort, which matches '
                                         'every publisher), reliable (every sample of a '
                                         'reliable publisher: lockstep), or best_effort',
                     choices=('auto', 'reliable', 'best_effort'), read_only=True)
    hold: str = param('', description='one of topics, subscribed to last: once every topic of '
                                      'hold_until has a matched publisher and every other one '
                                      'as many as the ROS graph knows of (at most '
                                      "hold_timeout). A peer that waits for this topic's "
                                      "subscribers (plant_sim waits for joint_states' in "
                                      'lockstep) then starts with the recorder hearing every '
                                      "topic. '': all at once", read_only=True)
    hold_until: tuple[str, ...] = param((), description='with hold: topics that must have a '
                                                        'matched publisher first, one a node '
                                                        '(pam-run --record names each node '
                                                        'of the loop by one)', read_only=True)
    hold_timeout: float = param(20.0, description='with hold: the longest wait; then it '
                                                  'subscribes all the same and warns, naming '
                                                  'the topics not matched', unit='s',
                                read_only=True)

    def validate(self, path: str) -> None:
        """What the recorder needs before it creates a bag (the hold's topics are checked by
        the node, against the names it resolves)."""
        if not self.output:
            raise ConfigError('output', 'the bag directory is required (-p output:=DIR)')
        try:
            data = json.loads(self.custom_data)
        except ValueError as e:
            raise ConfigError('custom_data', f'must be a JSON object: {e}') from None
        if not isinstance(data, dict):
            raise ConfigError('custom_data', f'must be a JSON object, got {self.custom_data}')
        if not self.hold_timeout > 0.0:
            raise ConfigError('hold_timeout', f'must be > 0 s, got {self.hold_timeout!r}')
        if self.hold_until and not self.hold:
            raise ConfigError('hold_until', 'given without hold (the topic subscribed to '
                                            'last)')

    def custom(self) -> dict[str, str]:
        """custom_data as metadata.yaml stores it: strings."""
        return {str(k): str(v) for k, v in json.loads(self.custom_data).items()}

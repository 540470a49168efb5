"""The excitation node's rules without ROS (core.bringup.excitation.ExcitationLoop): inputs
checked, dt from the stamps, the experiment's end, arming, what is logged, the diagnostic."""

import math

from pam_control.core.bringup.excitation import Excitation, ExcitationConfig, ExcitationLoop
from pam_control.core.config.settings import ERROR, OK, WARN

MS = 1_000_000


def armed(**kw):
    loop = ExcitationLoop(ExcitationConfig(**kw), 'pam_joint')
    loop.activate()
    return loop


def test_each_joint_state_steps_the_experiment_by_its_stamps_dt():
    loop, ref = armed(), Excitation(ExcitationConfig())
    for k in range(5):
        v = loop.joint_state(k * MS, ['pam_joint'], [0.0], [0.0])
        assert v == ref.step(0.0, 0.0, 0.0, 0.0, 0.0, None, 0.0 if k == 0 else 0.001).v_cmd
    assert loop.steps == 5 and loop.exc.t == ref.t


def test_an_old_stamp_is_dropped_and_a_missing_joint_ends_the_experiment_safely():
    loop = armed(safe_voltage=0.25)
    assert loop.joint_state(2 * MS, ['pam_joint'], [0.0], [0.0]) is not None
    assert loop.joint_state(2 * MS, ['pam_joint'], [0.0], [0.0]) is None     # repeated
    assert loop.joint_state(1 * MS, ['pam_joint'], [0.0], [0.0]) is None     # older
    assert loop.rejected == 2
    assert loop.take_log() == [('warn', 'input not used: out-of-order or repeated joint_states '
                                        'stamp (1 so far)')]            # the first only
    assert loop.joint_state(3 * MS, ['other'], [0.0], [0.0]) == 0.25
    assert loop.exc.stopped == 'no valid joint state (non-finite or missing)'
    level, message, _ = loop.health()
    assert level == ERROR and message.startswith('stopped: no valid joint state')
    assert loop.rejected == 3                   # counted; logged at the 1st and each 1000th
    [(level, message)] = loop.take_log()
    assert level == 'error' and 'commanding the safe voltage 0.25 V' in message
    assert loop.joint_state(4 * MS, ['pam_joint'], [math.nan], [0.0]) == 0.25
    assert loop.take_log() == []                # the end is said once


def test_disarmed_no_command_and_rearmed_the_experiment_starts_again():
    loop = ExcitationLoop(ExcitationConfig(duration=0.003, ramp_time=0.001), 'pam_joint')
    assert loop.health()[:2] == (OK, 'inactive: not commanding')
    assert loop.joint_state(0, ['pam_joint'], [0.0], [0.0]) is None          # not armed
    loop.activate()
    assert loop.health()[:2] == (WARN, 'waiting for joint_states')
    for k in range(6):
        loop.joint_state(k * MS, ['pam_joint'], [0.0], [0.0])
    assert loop.exc.done and loop.health()[:2] == (OK, 'complete: holding the safe voltage')
    assert loop.take_log()[-1][0] == 'info'
    assert loop.deactivate() == 0.0 and not loop.active
    loop.activate()                                                           # again
    assert not loop.exc.done and loop.last_ns is None
    assert 'starts from its beginning' in loop.take_log()[0][1]
    assert loop.joint_state(0, ['pam_joint'], [0.0], [0.0]) is not None       # stamps anew

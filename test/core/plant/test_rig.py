"""The rig's valve line and encoder, each alone, against closed forms."""

import dataclasses
import math

import pytest

from pam_control.core.plant.model import HYSTERESIS_ELEMENTS, LinearPlantConfig, PlantConfig
from pam_control.core.plant.plant_loop import PlantLoop
from pam_control.core.plant.rig import (Encoder, FrictionConfig, SensorConfig, ValveConfig,
                                        ValveLine, dead_zone)
from pam_control.core.config.settings import PlantSimSettings
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

B0 = 2.0


def double_integrator(**rig):
    """x1'' = b0 u: a constant input gives a polynomial the RK4 step integrates exactly."""
    cfg = PlantConfig(model='linear', u_M=10.0, linear=LinearPlantConfig(0.0, 0.0, B0), **rig)
    return PlantLoop(cfg, PlantSimSettings(mode='lockstep'))


def test_the_dead_zone_is_continuous_and_zero_inside():
    assert [dead_zone(u, 0.2) for u in (-1.0, -0.2, 0.0, 0.1, 0.2, 0.5)] == \
        pytest.approx([-0.8, 0.0, 0.0, 0.0, 0.0, 0.3])


def test_a_deadband_shifts_the_input_the_plant_sees():
    lp = double_integrator(valve=ValveConfig(deadband=0.25))
    lp.apply(1.0)
    for k in range(100):
        lp.advance(k * 1e-3, 1e-3, 1)
    assert lp.u == 1.0                                   # what the driver reports
    assert lp.u_valve == 0.75                            # what the muscles get
    assert lp.x2 == pytest.approx(B0 * 0.75 * 0.1, rel=1e-12)


@pytest.mark.parametrize('delay', [0.0025, 0.003, 0.01])
def test_a_transport_delay_starts_the_response_late_by_exactly_the_delay(delay):
    # a step of u at t = 0 through a delay that is not a whole number of steps: x2 = 0 until
    # t = delay, then b0 u (t - delay), and x1 = b0 u (t - delay)^2 / 2
    lp = double_integrator(valve=ValveConfig(delay=delay))
    h, u = 1e-3, 0.5
    lp.apply(u)
    for k in range(20):
        t = k * h
        lp.advance(t, h, 1)
        te = max(t + h - delay, 0.0)
        assert lp.x2 == pytest.approx(B0 * u * te, abs=1e-14)
        assert lp.x1 == pytest.approx(0.5 * B0 * u * te * te, abs=1e-14)


def _double_integrator_deriv(t, x1, x2, u):
    return x2, B0 * u


def test_commands_through_the_delay_keep_their_order_and_spacing():
    # u = 1 from 0.0015 and 2 from 0.0025 (0 before): x2 = b0 (0.0005) at 0.002, b0 (0.001 + 2
    # 0.0005) at 0.003, split within the steps where the changes fall
    v = ValveLine(ValveConfig(delay=0.0015))
    v.command(0.0, 1.0)
    v.command(0.001, 2.0)
    x1 = x2 = 0.0
    seen = []
    for k in range(4):
        x1, x2 = v.integrate(_double_integrator_deriv, v.s, k * 1e-3, x1, x2, 1e-3)
        seen.append((v.u_set, x2))
    assert [u for u, _ in seen] == [0.0, 1.0, 2.0, 2.0]
    assert [x for _, x in seen] == pytest.approx([0.0, B0 * 0.0005, B0 * 0.002, B0 * 0.004],
                                                 rel=1e-12, abs=1e-15)


def test_a_ring_of_pending_changes_grows_and_keeps_their_order():
    # 400 changes within a 50 ms delay, commanded ten times as often as the ring was sized for
    v = ValveLine(ValveConfig(delay=0.05), period=1e-3)
    first = len(v.s)
    for k in range(400):
        v.command((k + 0.5) * 1e-4, float(k + 1))         # mid-step: no ties
    assert len(v.s) > first and v.s[4] == 0.0
    x1 = x2 = 0.0
    for k in range(900):
        x1, x2 = v.integrate(_double_integrator_deriv, v.s, k * 1e-4, x1, x2, 1e-4)
        # after step k the changes commanded up to step k - 500 have taken effect
        assert v.u_set == float(min(max(k - 499, 0), 400)), k


def test_the_encoder_quantizes_x1_to_its_counts():
    e = Encoder(SensorConfig(counts_per_rev=4096))
    q = 2.0 * math.pi / 4096
    for x in (0.0, 0.3 * q, 0.6 * q, -2.4 * q, 1.234567):
        x1, _ = e.sample(0.0, x, 0.0)
        assert x1 / q == pytest.approx(round(x1 / q), abs=1e-9)   # a whole count
        assert abs(x1 - x) <= 0.5 * q + 1e-15


def test_the_encoder_velocity_follows_a_ramp_through_its_filter():
    # x1 = w t: the backward difference averages w (the counts' rounding errors do not add up),
    # and the first-order low-pass at fc settles to it with time constant 1 / (2 pi fc)
    fc, w, dt = 50.0, 0.37, 1e-3
    e = Encoder(SensorConfig(counts_per_rev=4096, velocity_cutoff=fc))
    xs = [e.sample(k * dt, w * k * dt, w)[1] for k in range(400)]
    assert xs[0] == 0.0
    tail = xs[200:]
    assert sum(tail) / len(tail) == pytest.approx(w, rel=0.02)
    # one count per sample is 1.53 rad/s; the filter brings its ripple well under that
    assert max(tail) - min(tail) < 0.5 * (2.0 * math.pi / 4096) / dt


def test_an_encoder_that_is_off_reports_the_exact_state():
    e = Encoder(SensorConfig())
    assert e.sample(0.1, 0.123456789, -0.5) == (0.123456789, -0.5)


def test_the_rig_effects_off_leave_the_simulation_exact_and_on_change_it():
    base = simulate(load_scenario('physical_sin')).metrics['rms_error']
    assert base == 0.011953866623268533
    delayed = simulate(load_scenario('physical_sin', ['plant.valve.delay=0.04'])).metrics
    assert delayed['rms_error'] > 10 * base               # the limit cycle the issue saw


@pytest.mark.parametrize('name, effect', [
    ('case1_sin', 'plant.valve.delay=0.01'), ('case1_sin', 'plant.sensor.counts_per_rev=4096'),
    ('case1_sin', 'plant.friction.coulomb=0.1'),
    ('physical_sin', 'plant.physical.hysteresis=0.05')])
def test_the_continuous_mode_refuses_the_rig(name, effect):
    sc = load_scenario(name, ['sim.mode=continuous', effect])
    with pytest.raises(ValueError, match='need the sampled mode'):
        simulate(sc)


def test_a_measurement_delay_delays_what_the_encoder_counts():
    # sim.measurement_delay on top of the encoder: the controller gets the counts of D ago
    sc = load_scenario('physical_sin', ['plant.sensor.counts_per_rev=4096',
                                        'sim.measurement_delay=0.002', 'sim.duration=1.0'])
    r = simulate(sc)
    q = 2.0 * math.pi / 4096
    y1 = r['e'] + r['y_r']                               # what the controller measured
    assert all(abs(y / q - round(y / q)) < 1e-6 for y in y1)


def test_a_change_of_the_plant_keeps_the_valve_line():
    sc = load_scenario('case1_sin', ['plant.valve.delay=0.01'])
    lp = PlantLoop(sc.plant, PlantSimSettings(mode='lockstep'))
    line = lp.valve.s
    lp.set_plant(dataclasses.replace(sc.plant, u_M=1.0))
    assert lp.valve.s is line


def test_the_pressure_lag_has_the_first_order_step_response():
    # x2' = b0 u_out, u_out' = (u - u_out) / tau: u_out = u (1 - e^(-t/tau)),
    # x2 = b0 u (t - tau (1 - e^(-t/tau))), x1 = b0 u (t^2/2 - tau t + tau^2 (1 - e^(-t/tau)))
    tau, u, h = 0.04, 0.5, 1e-3
    lp = double_integrator(valve=ValveConfig(tau=tau))
    lp.apply(u)
    for k in range(200):
        lp.advance(k * h, h, 1)
        t = (k + 1) * h
        g = 1.0 - math.exp(-t / tau)
        assert lp.u_valve == pytest.approx(u * g, rel=1e-7)      # RK4 of the lag
        assert lp.x2 == pytest.approx(B0 * u * (t - tau * g), rel=1e-7, abs=1e-10)
        assert lp.x1 == pytest.approx(B0 * u * (t * t / 2 - tau * t + tau * tau * g),
                                        rel=1e-6, abs=1e-10)
    assert lp.u == u                                     # the driver reports what it wrote


def test_lagged_pressures_stay_within_the_supply_and_reach_the_diagnostics():
    sc = load_scenario('physical_sin', ['plant.valve.tau=0.03'])
    lp = PlantLoop(sc.plant, PlantSimSettings(mode='lockstep'))
    c = sc.plant.physical
    for k in range(300):                                 # a bang-bang command at the bound
        lp.apply(100.0 if (k // 20) % 2 else -100.0)
        lp.advance(k * 1e-3, 1e-3, 1)
        P1, P2 = lp.pressures()
        assert 0.0 <= P1 <= c.P_supply and 0.0 <= P2 <= c.P_supply
        assert abs(lp.u_valve) <= sc.plant.u_M
    values = dict(lp.report(1000.0)[2])
    assert values['muscle_pressures_MPa'] == f'{P1:.4f}, {P2:.4f}'
    assert float(values['valve_output_voltage']) == pytest.approx(lp.u_valve, abs=1e-4)


def linear_plant(d1=0.0, **rig):
    cfg = PlantConfig(model='linear', u_M=100.0, linear=LinearPlantConfig(d1, 0.0, B0), **rig)
    return PlantLoop(cfg, PlantSimSettings(mode='lockstep'))


def test_coulomb_friction_holds_a_joint_pushed_below_it_exactly_still():
    lp = linear_plant(friction=FrictionConfig(coulomb=1.0))
    lp.apply(0.4)                                        # b0 u = 0.8 < 1
    for k in range(500):
        lp.advance(k * 1e-3, 1e-3, 1)
        assert (lp.x1, lp.x2) == (0.0, 0.0)


def test_coulomb_friction_takes_its_level_off_a_push_above_it():
    lp = linear_plant(friction=FrictionConfig(coulomb=1.0))
    lp.apply(1.5)                                        # b0 u = 3: x2 = (3 - 1) t
    for k in range(100):
        lp.advance(k * 1e-3, 1e-3, 1)
    assert lp.x2 == pytest.approx(2.0 * 0.1, rel=1e-12)
    assert lp.x1 == pytest.approx(0.5 * 2.0 * 0.1 ** 2, rel=1e-12)


def test_a_coasting_joint_stops_and_stays_stopped_without_chattering():
    lp = linear_plant(friction=FrictionConfig(coulomb=2.0))
    lp.x2 = 0.3                                          # stops after 0.15 s
    lp.apply(0.0)
    v = []
    for k in range(400):
        lp.advance(k * 1e-3, 1e-3, 1)
        v.append(lp.x2)
    assert v[100] == pytest.approx(0.3 - 2.0 * 0.101, rel=1e-9)
    assert all(x == 0.0 for x in v[151:])                # still, not +-tiny
    assert lp.x1 == pytest.approx(0.3 ** 2 / (2 * 2.0), rel=2e-2)


def test_stick_slip_under_a_slow_ramp_through_a_spring():
    # x2' = -k x1 + b0 u(t) - friction, u a slow ramp: with breakaway above the Coulomb level the
    # joint sticks, breaks loose when the spring force passes the static level, and sticks again
    k, a_c, a_s = 100.0, 1.0, 2.0
    lp = linear_plant(d1=-k, friction=FrictionConfig(coulomb=a_c, static=a_s,
                                                     stribeck_velocity=0.005))
    h, phases, stuck_prev = 1e-3, 0, False
    for n in range(9000):                                # each stick lasts ~2 s
        t = n * h
        lp.apply(0.5 * t)                                # b0 u = t (rad/s^2)
        lp.advance(t, h, 1)
        stuck = lp.x2 == 0.0
        if stuck:
            assert abs(-k * lp.x1 + B0 * 0.5 * t) <= a_s + 1e-9 + B0 * 0.5 * h   # held by it
        phases += stuck and not stuck_prev
        stuck_prev = stuck
    assert phases >= 3                                   # stick, slip, stick, ...
    assert lp.valve.stuck_steps > 1000


def physical(h, **kw):
    from pam_control.core.plant.model import PhysicalPlant
    sc = load_scenario('physical_sin')
    return PhysicalPlant(dataclasses.replace(sc.plant.physical, hysteresis=h, **kw), 5.0)


def test_the_hysteresis_loop_has_the_width_asked_for_and_no_rate():
    h = 0.08
    p0, p = physical(0.0), physical(h)
    F_static = p0.forces(0.0, 1.0)[0]
    amp = 3 * p.cfg.hysteresis_strain / p.a        # well past the branches' saturation
    xs = [amp * math.sin(2 * math.pi * k / 400) for k in range(801)]
    up = down = None
    for a, b in zip(xs, xs[1:]):
        p.hysteresis_step(a, b)
        if abs(b) < 1e-12 or (a < 0.0 <= b) or (a > 0.0 >= b):
            if b >= a:
                up = p.forces(0.0, 1.0)[0]         # muscle 1 contracting through x1 = 0
            else:
                down = p.forces(0.0, 1.0)[0]
    assert up == pytest.approx(F_static * (1 - h), rel=1e-9)
    assert down == pytest.approx(F_static * (1 + h), rel=1e-9)
    # rate-independent: the same monotone path in 1 step or in 50 leaves the same state
    q1, q2 = physical(h), physical(h)
    q1.hysteresis_step(0.0, 0.2 * amp)             # 0.6 of the strain: some elements slip
    for k in range(50):
        q2.hysteresis_step(0.004 * k * amp, 0.004 * (k + 1) * amp)
    assert q1.hyst == pytest.approx(q2.hyst)                 # both muscles' elements
    assert q1._factors == pytest.approx(q2._factors)
    assert -1.0 < q1.hyst[HYSTERESIS_ELEMENTS - 1] < 1.0    # muscle 1's last has not slipped


def test_without_hysteresis_the_plant_keeps_its_own_fast_deriv():
    p = physical(0.0)
    assert p.hyst is None and p._deriv.__code__ is not physical(0.05)._deriv.__code__


def test_a_breakaway_below_the_coulomb_level_is_refused():
    with pytest.raises(ValueError, match='plant.friction.static'):
        load_scenario('physical_sin', ['plant.friction.coulomb=0.5', 'plant.friction.static=0.2'])

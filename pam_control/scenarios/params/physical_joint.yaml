# Default physical parameter set of the antagonistic PAM joint, (1)-(4). Units are SI except
# pressures in MPa (the force map's unit). Derived by (9) at this bias point (pam-sim writes them
# to metrics.json, parameters.plant.physical.derived_*):
#   with ku, as (3) gives:       d1 = -311.0 1/s^2, d2 = -7.0 1/s, b0 = 84.87 rad/(s^2 V),
#                                b2 = 25.69 rad/(s^2 V rad^2) (the theta^2 gain (6) drops)
#   with k0*ku, as (9) prints:   b0 = 5.09 (16.7 times smaller; units MPa^2/V^2 do not even fit)
# Natural frequency sqrt(-d1) = 17.6 rad/s, damping ratio 0.20, static gain 0.27 rad/V.
plant:
  model: physical
  physical:
    # Force map F = P (C1 eps^2 + C2 eps + C3) + C4 of a Festo DMSP-20-300: least-squares fit to
    # the force maps measured by Martens & Boblan, Actuators 6(4):33, 2017; valid for
    # 0 <= eps <= 0.25. Below about 0.18 MPa at eps0 the map gives F < 0: the muscle goes slack
    # and the model clamps F >= 0.
    C1: 35676.0    # N/MPa
    C2: -17558.0   # N/MPa
    C3: 2816.0     # N/MPa
    C4: -208.0     # N
    eps_max: 0.25  # validity of the fit; end stops keep 0 <= eps1,2 <= eps_max
    # eps0 = 0.125: the middle of the fit's range, so each muscle can contract and extend by the
    # same amount; the joint range is then +-eps0 l0 / r = +-1.25 rad.
    eps0: 0.125
    l0: 0.300      # m, nominal length of the DMSP-20-300
    # r = 0.03 m: pulley radius that maps the +-12.5 % contraction onto +-1.25 rad (+-72 deg),
    # a usual range for a PAM elbow or knee.
    r: 0.03
    # J = 0.05 kg m^2: a 0.3 m aluminium link of 0.5 kg (m L^2 / 3 = 0.015) with a 0.4 kg tip
    # load (0.036); rounded.
    J: 0.05
    # b_v = 0.35 N m s/rad: damping ratio 0.2 at the bias stiffness; PAM joints are lightly
    # damped (rubber hysteresis and bearing friction only).
    b_v: 0.35
    # Proportional pressure valves driven at 0-10 V for 0-0.6 MPa: P = 0.06 MPa/V * voltage, so
    # k0 = ku = 0.06 MPa/V; valve 1 gets u0 + u, valve 2 gets u0 - u.
    k0: 0.06
    ku: 0.06
    # u0 = 5 V: mid-range bias, P0 = 0.3 MPa, so |u| <= 5 V keeps both valves within 0-10 V.
    u0: 5.0
    P_supply: 0.6  # MPa
  u_M: 5.0         # V: |u| beyond u0 would ask a valve for a voltage outside 0-10 V
  x0: [0.0, 0.0]
controller:
  b0: plant        # b0_source: (9) with ku; "eq9" for what the paper's printed (9) does
  v_limit: 10.0    # V, hardware bound of the valve driver's input
  saturation: {u_M: 5.0}   # the valve bound, as known: the margin (the joint is stable: 1)
  # c1 = c2 = 20: the local stiffness falls from -311 to -122 1/s^2 over the range (slack
  # muscle, theta^2 gain), so the -d1_hat x1 cancellation can be off by ~190 1/s^2;
  # c1 c2 + 1 = 401 dominates that (c = 10, i.e. 101, let the joint run into its end stop).
  gains: {c1: 20.0, c2: 20.0, ck1: 5.0, ck2: 5.0}
  adaptation:
    d10: -311.0    # leakage centres at the nominal (9) values
    d20: -7.0
    D0: 1.0
    eta_D: 1.0
    l_D: 0.1
  initial: {d1_hat: -311.0, d2_hat: -7.0, D_hat: 1.0}
  robust:
    d_term: tanh   # a real valve should not be asked to chatter
    boundary_layer: 0.05
    delta_c: 1.0
# the excitation experiment of the bring-up (pam-run --excite): 1 V multisine 0.2-5 Hz, 40 s,
# stopped at the joint limits (+-0.9 of the end stops at +-1.25 rad: +-1.125 rad, core.control.limits)
# or 10 rad/s
excitation: {amplitude: 1.0, duration: 40.0, v_limit: 10.0, velocity_limit: 10.0}

# A second physical parameter set: a smaller joint on two Festo DMSP-10-250 muscles, (1)-(4).
# Units are SI except pressures in MPa. Derived by (9) at this bias point (pam-sim writes them to
# metrics.json, parameters.plant.physical.derived_eq3):
#   d1 = -430.1 1/s^2, d2 = -6.0 1/s, b0 = 156.0 rad/(s^2 V), b2 = 4.9 rad/(s^2 V rad^2)
# Natural frequency sqrt(-d1) = 20.7 rad/s, damping ratio 0.14, static gain 0.36 rad/V: stiffer,
# more sensitive and lighter than the default joint (physical_joint.yaml: -311, -7, 84.9).
plant:
  model: physical
  physical:
    # Force map F = P (C1 eps^2 + C2 eps + C3) + C4 of a Festo DMSP-10-250. Form: the geometric
    # model of Chou & Hannaford (IEEE Trans. Robot. Autom. 12(1):90-102, 1996),
    # F = P k (a (1 - eps)^2 - b), i.e. C1 = k a, C2 = -2 k a, C3 = k (a - b). Its two
    # parameters are fitted to the two published points of the Festo DMSP datasheet: the
    # theoretical force 630 N at 0.6 MPa and no contraction, and no force at the maximum
    # contraction of 25 % of the nominal length (Festo: "the usable tensile force is at its
    # maximum at the start of the contraction and then decreases to zero in a virtually linear
    # manner"). So k (a - b) = 1050 N/MPa and a (1 - 0.25)^2 = b: k a = 2400, k b = 1350.
    # Not a measured map (the default's is): no slack offset (C4 = 0), and the fit is valid
    # for 0 <= eps <= 0.25 only. Martens & Boblan (Actuators 6(4):33, 2017) measured this
    # muscle too; their map is not reproduced here.
    C1: 2400.0     # N/MPa
    C2: -4800.0    # N/MPa
    C3: 1050.0     # N/MPa
    C4: 0.0        # N
    eps_max: 0.25
    eps0: 0.125    # the middle of the range, as for the default joint
    l0: 0.250      # m, nominal length of the DMSP-10-250
    # r = 0.02 m: +-eps0 l0 / r = +-1.56 rad of joint range
    r: 0.02
    # J = 0.01 kg m^2: a 0.25 m link of 0.2 kg (0.0042) with a 0.09 kg tip load (0.0056)
    J: 0.01
    # b_v = 0.06 N m s/rad: damping ratio 0.14, lightly damped like the default joint
    b_v: 0.06
    # Valves for 0-10 V -> 0-0.8 MPa (the DMSP-10's highest operating pressure):
    # k0 = ku = 0.08 MPa/V; bias u0 = 4 V, P0 = 0.32 MPa
    k0: 0.08
    ku: 0.08
    u0: 4.0
    P_supply: 0.8  # MPa
  u_M: 4.0         # V: |u| <= u0 keeps the low valve at >= 0 V
  x0: [0.0, 0.0]
controller:
  b0: plant
  v_limit: 10.0
  saturation: {u_M: 4.0}
  gains: {c1: 20.0, c2: 20.0, ck1: 5.0, ck2: 5.0}    # the default joint's gains, as shipped
  adaptation:
    d10: -430.1    # leakage centres at the nominal (9) values
    d20: -6.0
    D0: 1.0
    eta_D: 1.0
    l_D: 0.1
  initial: {d1_hat: -430.1, d2_hat: -6.0, D_hat: 1.0}
  robust:
    d_term: tanh
    boundary_layer: 0.05
    delta_c: 1.0
# the excitation experiment of the bring-up (pam-run --excite): 1 V multisine 0.2-5 Hz, 40 s,
# stopped at the joint limits (+-0.9 of the end stops at +-1.56 rad: +-1.41 rad, core.control.limits)
# or 12 rad/s
excitation: {amplitude: 1.0, duration: 40.0, v_limit: 10.0, velocity_limit: 12.0}

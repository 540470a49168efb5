# The default muscle (params/physical_joint.yaml) on a rig as a lab builds it: the effects of
# docs/rig.md at a realistic size. Every value below is an assumption of size, not a
# measurement of one rig; identify your own (docs/rig.md says what each looks like in data).
extends: physical_joint.yaml
plant:
  valve:
    # A proportional pressure regulator feeding a muscle through a tube settles in tens of
    # milliseconds, more for a large muscle: 40 ms, the middle of 30-50 ms.
    tau: 0.04          # s
    # Serial or fieldbus transfer to the valve and its internal sampling: 7.5 ms (5-10 ms),
    # not a whole number of 1 ms control periods on purpose.
    delay: 0.0075      # s
    # Spool overlap or regulator dead band (docs/rig.md: Camozzi's PRE series documents a
    # settable one): 0.05 V of the 0-10 V input.
    deadband: 0.05     # V
  physical:
    # Force hysteresis of a braided muscle is several percent of the force (Capace et al.,
    # Actuators 8(2):49, 2019, model it with a multistate friction model, a Maxwell-slip
    # model; Liu et al., J. Mech. Eng. 63(1):56, 2017, with Prandtl-Ishlinskii operators):
    # a 7 % half-width, saturating over 1 % of contraction.
    hysteresis: 0.07
    hysteresis_strain: 0.01
  friction:
    # The peak muscle torque is about 15 N m (r (F1 - F2) at x1 = 0 with one muscle at
    # P_supply, the other empty): 3 % Coulomb, 4 % breakaway (bearings and cable guides).
    coulomb: 0.45      # N m
    static: 0.6        # N m
    stribeck_velocity: 0.01   # rad/s
  sensor:
    counts_per_rev: 4096      # a 12-bit encoder: 1.53 mrad per count
    velocity_cutoff: 100.0    # Hz, the driver's low-pass on the counts' difference
# The bring-up's excitation on this rig: 2 V, twice the default muscle's. At 1 V the joint
# sticks near its reversals and the muscles' hysteresis acts as a stiffness (pam-identify
# refuses: too little excitation); 2 V moves it to 0.59 rad, inside the 1.125 rad limit
excitation: {amplitude: 2.0}

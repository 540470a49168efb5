# ROS 2 params file for the three nodes on scenario rig_step. The scenario (pam_control/scenarios/)
# holds every value; set any parameter here to override it, e.g.
#   controller.gains.c1: 2.0       (floats as 2.0: ROS takes the type from the default)
# The joint's range (node.position_limits, node.velocity_limit of the controller and
# the reference: a reference beyond it is clamped) comes from the scenario:
# [-1.125, 1.125] rad here, 0.9 of the end stops.
# A rig with a smaller range sets it, e.g.
#   node.position_limits: [-0.4, 0.4]
/**:
  ros__parameters:
    scenario: rig_step

# ROS 2 params file for the three nodes on scenario case2_exp. The scenario (pam_control/scenarios/)
# holds every value; set any parameter here to override it, e.g.
#   controller.gains.c1: 2.0       (floats as 2.0: ROS takes the type from the default)
# The joint's range (node.position_limits, node.velocity_limit of the controller and
# the reference: a reference beyond it is clamped) comes from the scenario:
# none on the linear model.
# A rig with a smaller range sets it, e.g.
#   node.position_limits: [-0.4, 0.4]
/**:
  ros__parameters:
    scenario: case2_exp

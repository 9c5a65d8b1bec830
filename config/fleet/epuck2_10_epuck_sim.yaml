# Ten simulated e-puck2 robots in one process, /robot_0 ... /robot_9, each at the start of
# config/robots/epuck2/scenario.yaml in its own odom frame (its seed is its number). After
# the profile's simulator file, whose /**/epuck_sim block they all share:
#   ros2 run ddmr_lti_controller epuck_sim_fleet --ros-args \
#       --params-file $SHARE/config/robots/epuck2/epuck_sim.yaml \
#       --params-file $SHARE/config/fleet/epuck2_10_epuck_sim.yaml
# A robot's own block (below) wins over the shared one for what it sets: give it another
# initial_pose or plant (wheel_radius_scale, actuation_latency, ...) there. Beside it:
# config/fleet/epuck2_10_lti_controller.yaml. docs/fleet.md has the rest.
/epuck_sim_fleet:
  ros__parameters:
    robots: ["/robot_0", "/robot_1", "/robot_2", "/robot_3", "/robot_4", "/robot_5", "/robot_6", "/robot_7", "/robot_8", "/robot_9"]
/robot_0/epuck_sim:
  ros__parameters:
    seed: 0
/robot_1/epuck_sim:
  ros__parameters:
    seed: 1
/robot_2/epuck_sim:
  ros__parameters:
    seed: 2
/robot_3/epuck_sim:
  ros__parameters:
    seed: 3
/robot_4/epuck_sim:
  ros__parameters:
    seed: 4
/robot_5/epuck_sim:
  ros__parameters:
    seed: 5
/robot_6/epuck_sim:
  ros__parameters:
    seed: 6
/robot_7/epuck_sim:
  ros__parameters:
    seed: 7
/robot_8/epuck_sim:
  ros__parameters:
    seed: 8
/robot_9/epuck_sim:
  ros__parameters:
    seed: 9

# Ten e-puck2 controllers in one process, /robot_0 ... /robot_9, after the profile's
# controller file (the shipped K, a Path on each robot's ~/reference):
#   ros2 run ddmr_lti_controller lti_controller_fleet --ros-args \
#       --params-file $SHARE/config/robots/epuck2/lti_controller.yaml \
#       --params-file $SHARE/config/fleet/epuck2_10_lti_controller.yaml
# and a Path per robot, e.g. ddmr-reference $SHARE/config/robots/epuck2/scenario.yaml
# --ros-args -r __ns:=/robot_3 (or ddmr-fleet, which starts all of it). Each controller
# stops its robot when it is more than max_tracking_error from its reference.
/lti_controller_fleet:
  ros__parameters:
    robots: ["/robot_0", "/robot_1", "/robot_2", "/robot_3", "/robot_4", "/robot_5", "/robot_6", "/robot_7", "/robot_8", "/robot_9"]
/**/lti_controller:
  ros__parameters:
    max_tracking_error: 0.5        # [m] the divergence guard

# lti_controller for the e-puck2 behind its ROS 2 driver (or config/robots/epuck2/epuck_sim.yaml):
#   ros2 run ddmr_lti_controller lti_controller --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/robots/epuck2/lti_controller.yaml
# K is the shipped config/robots/epuck2/gains.yaml (its header says how it was made and
# what it gives on robots and trajectories it never saw). The reference is a nav_msgs/Path
# with absolute stamps on ~/reference (a planner's, or `ddmr-reference SCENARIO`). One
# command answers each odometry message (trigger odom): it reaches the driver before its
# next 64 ms loop, which is the one loop of latency K was synthesised for.
/**/lti_controller:
  ros__parameters:
    gains_file: "package://ddmr_lti_controller/config/robots/epuck2/gains.yaml"
    reference_topic: true
    wheel_radius: 0.02             # [m] (read-only; must be the gains file's)
    wheel_base: 0.05685            # [m] (read-only; must be the gains file's)
    max_wheel_speed: 7.53          # [rad/s]
    control_period: 0.064          # [s] (read-only; the gains file's)
    use_stamped: false             # the driver takes Twist
    trigger: "odom"                # a command per odometry message
    cmd_keepalive_period: 0.0      # [s] none with trigger odom
    odom_timeout: 0.5              # [s] about 8 loops without odometry -> zero command
    max_pose_jump: 0.5             # [m]
    odom_queue_depth: 10
    odom_frame: "odom"
    base_frame: "base_link"

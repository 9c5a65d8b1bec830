# lti_controller for the Webots e-puck behind diff_drive_controller on Jazzy (or
# config/robots/webots_epuck/epuck_sim.yaml):
#   ros2 run ddmr_lti_controller lti_controller --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/robots/webots_epuck/lti_controller.yaml
# K is the shipped config/robots/webots_epuck/gains.yaml (its header says how it was made
# and what it gives on robots and trajectories it never saw). The wheel base is the
# ros2_control.yml's corrected 0.05694 m, the one diff_drive_controller converts the twist
# with. The reference is a nav_msgs/Path with absolute stamps on ~/reference. One
# TwistStamped answers each odometry message (trigger odom), before the next 50 Hz update.
/**/lti_controller:
  ros__parameters:
    gains_file: "package://ddmr_lti_controller/config/robots/webots_epuck/gains.yaml"
    reference_topic: true
    wheel_radius: 0.02             # [m] (read-only; must be the gains file's)
    wheel_base: 0.05694            # [m] (read-only; 0.052 x 1.095, must be the gains file's)
    max_wheel_speed: 6.28          # [rad/s]
    control_period: 0.02           # [s] (read-only; the gains file's)
    use_stamped: true              # diff_drive_controller on Jazzy takes TwistStamped only
    trigger: "odom"                # a command per odometry message
    cmd_keepalive_period: 0.0      # [s] none with trigger odom
    odom_timeout: 0.5              # [s]
    max_pose_jump: 0.5             # [m]
    odom_queue_depth: 10
    odom_frame: "odom"
    base_frame: "base_link"

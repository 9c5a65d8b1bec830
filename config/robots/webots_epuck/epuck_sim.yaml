# epuck_sim playing the Webots e-puck behind ros2_control's diff_drive_controller
# (webots_ros2_epuck on Jazzy), as it presents itself: /cmd_vel as geometry_msgs/TwistStamped
# only (a reliable queue of 10), /odom (odom -> base_link) at the controller's 50 Hz update,
# r = 0.02 m, the wheel separation 0.052 m x 1.095 = 0.05694 m its ros2_control.yml gives
# (the plant's effective one), the motors' maxVelocity 6.28 rad/s, a command acting at the
# next update (one update of actuation latency) and the 0.5 s cmd_vel_timeout:
#   ros2 run ddmr_lti_controller epuck_sim --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/robots/webots_epuck/epuck_sim.yaml
# Beside it: config/robots/webots_epuck/lti_controller.yaml. With Webots, launch
# webots_ros2_epuck instead of this file.
/**/epuck_sim:
  ros__parameters:
    wheel_radius: 0.02             # [m]
    wheel_base: 0.05694            # [m] 0.052 x 1.095
    max_wheel_speed: 6.28          # [rad/s] E-puck.proto maxVelocity (version "1")
    saturation: "clip"
    initial_pose: [-0.05, -0.45, 0.2]  # [m, m, rad] the start of config/robots/webots_epuck/scenario.yaml
    lockstep: false
    rate: 50.0                     # [Hz] the controller manager's update rate
    control_period: 0.02           # [s] (the bound of actuation_latency)
    max_time_step: 0.1             # [s]
    actuation_latency: 0.02        # [s] a command acts at the next update
    encoder_resolution: 0          # Webots' position sensors: the odometry is the true pose
    cmd_queue_depth: 10            # diff_drive_controller's cmd_vel subscription
    use_stamped: true              # Jazzy's diff_drive_controller takes TwistStamped only
    cmd_timeout: 0.5               # [s] diff_drive_controller's cmd_vel_timeout
    odom_frame: "odom"
    base_frame: "base_link"

# epuck_sim playing the paper's e-puck (Sec. IV), a robot commanded in wheel speeds that
# reports odometry at 50 Hz: cmd_vel as geometry_msgs/Twist (queue of 1), r = 0.0205 m,
# l = 0.052 m, +-7 rad/s, a command acting at the next 20 ms tick:
#   ros2 run ddmr_lti_controller epuck_sim --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/robots/paper/epuck_sim.yaml
# Beside it: config/robots/paper/lti_controller.yaml (a command every 0.4 s).
/**/epuck_sim:
  ros__parameters:
    wheel_radius: 0.0205           # [m]
    wheel_base: 0.052              # [m]
    max_wheel_speed: 7.0           # [rad/s]
    saturation: "clip"
    initial_pose: [-0.05, -0.55, 0.2]  # [m, m, rad] the start of config/robots/paper/scenario.yaml
    lockstep: false
    rate: 50.0                     # [Hz]
    control_period: 0.4            # [s] (the bound of actuation_latency)
    max_time_step: 0.1             # [s]
    actuation_latency: 0.02        # [s] a command acts at the next tick
    encoder_resolution: 1000       # counts per wheel revolution
    cmd_queue_depth: 1
    use_stamped: false             # Twist
    cmd_timeout: 1.0               # [s] above the 0.4 s period and its keep-alive
    odom_frame: "odom"
    base_frame: "base_link"

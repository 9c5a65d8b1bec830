# epuck_sim playing the e-puck2 behind its ROS 2 driver (cyberbotics/epuck_ros2), as the
# driver presents itself: cmd_vel as geometry_msgs/Twist with a queue of 1, odom
# (nav_msgs/Odometry, odom -> base_link) once per 64 ms loop from 1000-count encoders,
# r = 0.02 m, l = 0.05685 m, +-7.53 rad/s, and a command acting at the next loop (one loop
# of actuation latency after the odometry it answers):
#   ros2 run ddmr_lti_controller epuck_sim --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/robots/epuck2/epuck_sim.yaml
# Beside it: config/robots/epuck2/lti_controller.yaml. On the real robot, start the driver
# instead of this file.
/**/epuck_sim:
  ros__parameters:
    wheel_radius: 0.02             # [m] the driver's wheel_radius
    wheel_base: 0.05685            # [m] the driver's wheel_distance
    max_wheel_speed: 7.53          # [rad/s] 1108 steps/s x 0.0068 rad/step
    saturation: "clip"             # each wheel clipped, as the driver does
    initial_pose: [-0.05, -0.45, 0.2]  # [m, m, rad] the start of config/robots/epuck2/scenario.yaml
    lockstep: false
    rate: 15.625                   # [Hz] the driver's 64 ms loop
    control_period: 0.064          # [s] (the bound of actuation_latency)
    max_time_step: 0.2             # [s]
    actuation_latency: 0.064       # [s] a command acts at the driver's next loop
    encoder_resolution: 1000       # counts per wheel revolution
    cmd_queue_depth: 1             # the driver's cmd_vel subscription
    use_stamped: false             # Twist
    cmd_timeout: 0.5               # [s]
    odom_frame: "odom"
    base_frame: "base_link"

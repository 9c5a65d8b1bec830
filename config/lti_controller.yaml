# Parameters of the lti_controller node (ddmr_lti_controller.controller_node), e.g.
#   ros2 run ddmr_lti_controller lti_controller --ros-args --params-file config/lti_controller.yaml
# With gains_file set, that file's gain_matrix, features, observed, saturation, wheel_radius,
# wheel_base, max_wheel_speed and control_period override the values below.
lti_controller:
  ros__parameters:
    gains_file: ""                 # e.g. the output of `ddmr-synthesize config/epuck_line.yaml -o gains.yaml`
    # K (row-major, 2 x 3 for features pose) synthesized for config/epuck_line.yaml (lbfgs, J = 51.23)
    gain_matrix: [-4.9757366484496535, 5.03290752548658, -4.144127719511746,
                  -4.472280001844244, 4.445047375711716, -3.2941375321722295]
    features: pose                 # pose | pose_affine (read-only)
    observed: [x, y, theta]        # observed pose components (read-only)
    saturation: clip               # clip | scale
    wheel_radius: 0.0205           # [m] (read-only)
    wheel_base: 0.052              # [m] (read-only)
    max_wheel_speed: 7.0           # [rad/s]
    control_period: 0.4            # [s] (read-only); period of the timer trigger
    use_stamped: false             # true: TwistStamped on cmd_vel (Jazzy diff_drive_controller)
    trigger: odom                  # odom: one command per odometry (lockstep) | timer: every control_period
    controller_mode: lti           # lti | kanayama (needs scenario_file)
    kanayama_gains: [1.4, 450.0, 29.7]   # [k_x 1/s, k_y 1/m^2, k_theta 1/m]
    scenario_file: ""              # optional: enables ~/desired_path, ~/driven_path, ~/tracking_error
    odom_timeout: 0.5              # [s] no valid odometry -> one zero command, then hold
    max_pose_jump: 0.5             # [m] larger position jumps between odometry messages are ignored
    odom_queue_depth: 10           # odometry/command queue depth (read-only); raise for high-rate odometry
    odom_frame: odom
    base_frame: base_link

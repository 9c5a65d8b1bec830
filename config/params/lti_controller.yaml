# Parameters of the lti_controller node (ddmr_lti_controller.controller_node) in real time,
# beside config/params/epuck_sim.yaml, e.g.
#   ros2 run ddmr_lti_controller lti_controller --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/params/lti_controller.yaml
# K comes from gains_file, which gain_synthesis (config/params/gain_synthesis.yaml) or
# `ddmr-synthesize SCENARIO -o FILE` writes; its gain_matrix, features, observed, feedforward,
# saturation and control_period override the values below. Its wheel_radius, wheel_base and
# max_wheel_speed are the robot K was synthesised for: the values below must be the same, or
# the controller refuses to start (and names both). The tracking-error features need a
# reference: scenario_file or reference_topic.
# Without a gains file (gains_file: "") gain_matrix must be given, else the node does not start.
# "/**/lti_controller" applies in every namespace; strings are quoted for rcl's YAML parser.
/**/lti_controller:
  ros__parameters:
    gains_file: "~/.ros/ddmr_lti_controller/epuck_line_gains.yaml"
    features: "pose"               # "pose" | "pose_affine" | "tracking_error"
                                   # | "tracking_error_kanayama" | "tracking_error_scheduled"
    feedforward: "auto"            # "auto" (the features' default) | "none" | "twist" | "arc"
    reference_topic: false         # true: track ~/reference (nav_msgs/Path, absolute stamps)
    observed: ["x", "y", "theta"]  # observed pose components (read-only)
    saturation: "clip"             # "clip" | "scale"
    wheel_radius: 0.0205           # [m] (read-only)
    wheel_base: 0.052              # [m] (read-only)
    max_wheel_speed: 7.0           # [rad/s]
    control_period: 0.4            # [s] (read-only); period of the timer trigger
    use_stamped: false             # true: TwistStamped on cmd_vel (Jazzy diff_drive_controller)
    trigger: "timer"               # "timer": a command every control_period (real time)
                                   # "odom": one command per odometry (lockstep simulator)
    cmd_keepalive_period: 0.1      # [s] timer: re-publish the command in force (0: off)
    controller_mode: "lti"         # "lti" | "kanayama" (needs scenario_file)
    kanayama_gains: [1.4, 450.0, 29.7]   # [k_x 1/s, k_y 1/m^2, k_theta 1/m]
    scenario_file: ""              # optional: the reference (t = 0 at the first odometry); also
                                   # enables ~/desired_path, ~/driven_path, ~/tracking_error
    odom_timeout: 0.5              # [s] no valid odometry -> one zero command, then hold
    max_pose_jump: 0.5             # [m] larger position jumps between odometry messages are ignored
    odom_queue_depth: 10           # odometry/command queue depth (read-only); raise for high-rate odometry
    odom_frame: "odom"
    base_frame: "base_link"

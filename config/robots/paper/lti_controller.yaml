# lti_controller for the paper's e-puck (or config/robots/paper/epuck_sim.yaml): a command
# every 0.4 s on a timer, from the latest odometry, re-published every 0.1 s between:
#   ros2 run ddmr_lti_controller lti_controller --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/robots/paper/lti_controller.yaml
# K is the shipped config/robots/paper/gains.yaml (its header says how it was made and what
# it gives on robots and trajectories it never saw). The reference is a nav_msgs/Path with
# absolute stamps on ~/reference.
/**/lti_controller:
  ros__parameters:
    gains_file: "package://ddmr_lti_controller/config/robots/paper/gains.yaml"
    reference_topic: true
    wheel_radius: 0.0205           # [m] (read-only; must be the gains file's)
    wheel_base: 0.052              # [m] (read-only; must be the gains file's)
    max_wheel_speed: 7.0           # [rad/s]
    control_period: 0.4            # [s] (read-only; the gains file's)
    use_stamped: false
    trigger: "timer"               # a command every control_period
    cmd_keepalive_period: 0.1      # [s] re-published between two updates
    odom_timeout: 0.5              # [s]
    max_pose_jump: 0.5             # [m]
    odom_queue_depth: 10
    odom_frame: "odom"
    base_frame: "base_link"

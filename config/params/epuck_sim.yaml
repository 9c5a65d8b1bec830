# Parameters of the epuck_sim node (ddmr_sim.sim_node) for the paper scenario
# (config/scenarios/epuck_line.yaml): a real-time kinematic e-puck at 50 Hz, e.g.
#   ros2 run ddmr_lti_controller epuck_sim --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/params/epuck_sim.yaml
# "/**/epuck_sim" applies in every namespace (-r __ns:=/robot_1). Strings are quoted so that
# rcl's YAML 1.1 parser reads them as PyYAML does. For lockstep with a controller on
# `trigger: odom`, add -p lockstep:=true -p use_stamped:=true (both nodes use_stamped).
/**/epuck_sim:
  ros__parameters:
    wheel_radius: 0.0205           # [m]
    wheel_base: 0.052              # [m]
    max_wheel_speed: 7.0           # [rad/s]
    saturation: "clip"             # "clip" | "scale"
    initial_pose: [-1.5, 0.0, 0.0] # [m, m, rad]
    lockstep: false                # true: one control_period per received command (simulated time)
    rate: 50.0                     # [Hz] real-time tick rate
    max_time_step: 0.1             # [s] real time: longest elapsed time integrated at one tick
    control_period: 0.4            # [s] lockstep step
    cmd_timeout: 0.5               # [s] real time: no command for this long -> wheels stop
    odom_noise: [0.0, 0.0]         # [sigma_position m, sigma_heading rad]
    seed: 0
    wheel_radius_scale: [1.0, 1.0] # plant mismatch: simulated radii [s_R r, s_L r]
    wheel_base_scale: 1.0          # plant mismatch: simulated wheel base b l
    use_stamped: false
    odom_frame: "odom"
    base_frame: "base_link"

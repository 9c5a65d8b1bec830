# Parameters of the epuck_sim node (ddmr_sim.sim_node) for the paper scenario
# (config/epuck_line.yaml), e.g.
#   ros2 run ddmr_lti_controller epuck_sim --ros-args --params-file config/epuck_sim.yaml
# Real time by default; for lockstep with `trigger: odom` in the controller set lockstep: true.
epuck_sim:
  ros__parameters:
    wheel_radius: 0.0205           # [m]
    wheel_base: 0.052              # [m]
    max_wheel_speed: 7.0           # [rad/s]
    saturation: clip               # clip | scale
    initial_pose: [-1.5, 0.0, 0.0] # [m, m, rad]
    lockstep: false                # true: one control_period per received command (simulated time)
    rate: 50.0                     # [Hz] real-time step rate
    control_period: 0.4            # [s] lockstep step
    cmd_timeout: 0.5               # [s] real time: stale command -> zero
    odom_noise: [0.0, 0.0]         # [sigma_position m, sigma_heading rad]
    seed: 0
    use_stamped: false
    odom_frame: odom
    base_frame: base_link

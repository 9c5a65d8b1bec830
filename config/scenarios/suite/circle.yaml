# One lap of a 0.5 m circle in 60 s (v_r = 0.052 m/s, w_r = 0.105 rad/s), counter-clockwise.
name: circle
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: circle, center: [0.0, 0.0], radius: 0.5, angular_rate: 0.10471975511965977, phase: -1.5707963267948966}
initial_pose: [0.0, -0.5, 0.0]
duration: 60.0
control_period: 0.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
feedback: {features: "pose", saturation: "clip"}
synthesis: {method: "lbfgs", ensemble: none}  # the nominal robot: the reference case

# Tracking a curve with one constant K on the tracking error: an e-puck follows a 0.5 m
# circle counter-clockwise for one lap (60 s, v_r = 0.052 m/s, w_r = 0.105 rad/s), from
# 0.5 m off the start of the circle, with Kanayama's terms as features and the arc
# feed-forward (u = sat(u_ff + K phi(q, r(t)))). The circle case of the tracking benchmark.
name: epuck_circle
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: circle, center: [0.0, 0.0], radius: 0.5, angular_rate: 0.10471975511965977, phase: -1.5707963267948966}
initial_pose: [-0.5, -0.5, 0.0]
duration: 60.0
control_period: 0.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
feedback: {features: "tracking_error_kanayama", feedforward: "arc", saturation: "clip"}
synthesis: {method: "lbfgs"}

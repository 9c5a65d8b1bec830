# The paper's Sec. IV scenario: an e-puck tracks x^d = t/30 - 1, y^d = x^d + 1
# for 60 s from (-1.5, 0) m, heading 0, with P = diag(2, 2, 80), Q = diag(40, 40, 60)
# and a 0.4 s sampling period.
name: epuck_line
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: line, start: [-1.0, 0.0], velocity: [0.03333333333333333, 0.03333333333333333]}
initial_pose: [-1.5, 0.0, 0.0]
duration: 60.0
control_period: 0.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
feedback: {features: "pose", saturation: "clip"}
synthesis: {method: "lbfgs", ensemble: none}  # Sec. IV is the nominal robot

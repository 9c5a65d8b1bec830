# The paper's Sec. IV line (x^d = t/30 - 1, y^d = x^d + 1), from the paper's start pose.
name: line
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: line, start: [-1.0, 0.0], velocity: [0.03333333333333333, 0.03333333333333333]}
initial_pose: [-1.5, 0.0, 0.0]
duration: 60.0
control_period: 0.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
feedback: {features: "pose", saturation: "clip"}
synthesis: {method: "lbfgs", ensemble: none}  # the nominal robot: the reference case

# Point stabilisation: reach and hold the configuration (0, 0, 0); the terminal weight dominates.
name: point
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: point, pose: [0.0, 0.0, 0.0]}
initial_pose: [-0.5, 0.0, 0.0]
duration: 30.0
control_period: 0.4
weights: {P: [200, 200, 80], Q: [40, 40, 10]}
feedback: {features: "pose_affine", saturation: "clip"}
synthesis: {method: "lbfgs", ensemble: none}  # the nominal robot: the reference case

# A figure-eight x = 0.6 sin(wt), y = 0.3 sin(2wt), one period in 60 s.
name: figure_eight
robot: {wheel_radius: 0.0205, wheel_base: 0.052, max_wheel_speed: 7.0}
trajectory: {type: figure_eight, center: [0.0, 0.0], amplitude: [0.6, 0.3], period: 60.0}
initial_pose: [0.0, 0.0, 0.7853981633974483]
duration: 60.0
control_period: 0.4
weights: {P: [2, 2, 80], Q: [40, 40, 60]}
feedback: {features: "pose", saturation: "clip"}
synthesis: {method: "lbfgs", ensemble: none}  # the nominal robot: the reference case

# The tracking benchmark (bench/bench_tracking.py): every scenario from each initial pose.
# "on_track" starts on the reference, "offset" 0.5 m behind it along x (the paper's offset),
# "heading_90" on the reference position with a 90 degree heading error.
cases:
  line:
    scenario: line.yaml
    initial_poses:
      offset: [-1.5, 0.0, 0.0]
      on_track: [-1.0, 0.0, 0.7853981633974483]
      heading_90: [-1.0, 0.0, 2.356194490192345]
  circle:
    scenario: circle.yaml
    initial_poses:
      offset: [-0.5, -0.5, 0.0]
      on_track: [0.0, -0.5, 0.0]
      heading_90: [0.0, -0.5, 1.5707963267948966]
  figure_eight:
    scenario: figure_eight.yaml
    initial_poses:
      offset: [-0.5, 0.0, 0.7853981633974483]
      on_track: [0.0, 0.0, 0.7853981633974483]
      heading_90: [0.0, 0.0, 2.356194490192345]
  sinusoid:
    scenario: sinusoid.yaml
    initial_poses:
      offset: [-1.5, 0.0, 0.8977460693783675]
      on_track: [-1.0, 0.0, 0.8977460693783675]
      heading_90: [-1.0, 0.0, 2.468542396173264]
  point:
    scenario: point.yaml
    initial_poses:
      offset: [-0.5, 0.0, 0.0]
      on_track: [0.0, 0.0, 0.0]
      heading_90: [-0.5, 0.0, 1.5707963267948966]
# odometry noise on the paper line: [sigma_position m, sigma_heading rad], realisations
noise:
  scenario: line.yaml
  odom_noise: [0.01, 0.017453292519943295]
  realisations: 20
  seed: 1

# ddmr_lti_controller gains: method lbfgs, nominal J = 0.869885, E = 0.21569 m s
# scenario: config/robots/epuck2/scenario.yaml
# made by: ddmr-synthesize config/robots/epuck2/scenario.yaml -o config/robots/epuck2/gains.yaml
# ensemble: mean J = 2.15502 over 120 members; held-out 200: mean 1.96637, p95 5.35578, worst 8.65469, 0 diverged
# held-out trajectory #0 line v=0.055 m/s
# held-out trajectory #1 arc radius 0.22 m right v=0.072 m/s
# held-out trajectory #2 figure-eight 0.95 x 0.40 m, period 56.3 s
# held-out trajectory #3 spline v~0.061 m/s
# held-out trajectory #4 stop at 8.2 s for 7.8 s v=0.067 m/s
# held-out trajectory #5 line v=0.043 m/s
# held-out trajectory #6 arc radius 0.25 m right v=0.038 m/s
# held-out trajectory #7 figure-eight 0.60 x 0.21 m, period 38.2 s
# held-out trajectory #8 spline v~0.044 m/s
# held-out trajectory #9 stop at 13.1 s for 6.0 s v=0.064 m/s
# held-out trajectory #10 line v=0.046 m/s
# held-out trajectory #11 arc radius 0.32 m left v=0.047 m/s
# held-out trajectory #12 figure-eight 0.89 x 0.31 m, period 52.7 s
# held-out trajectory #13 spline v~0.046 m/s
# held-out trajectory #14 stop at 9.9 s for 7.9 s v=0.041 m/s
# held-out trajectory #15 line v=0.075 m/s
# held-out trajectory #16 arc radius 0.29 m left v=0.044 m/s
# held-out trajectory #17 figure-eight 0.67 x 0.39 m, period 49.1 s
# held-out trajectory #18 spline v~0.052 m/s
# held-out trajectory #19 stop at 12.3 s for 5.3 s v=0.044 m/s
# spectral radius of the nominal loop along the reference: 0.975
/**:
  ros__parameters:
    gain_matrix: [50.88025850496543, 3.3811663729096213, 15.374402568930918, 51.34909877026654, 28.630537544939543,
      38.42411627295633, 41.653021518009126, 3.812816958684465, 5.356512631371091, -225.87580607516907,
      -1.7513472331150775, 53.26554870616018]
    features: "tracking_error_kanayama"
    observed: ["x", "y", "theta"]
    feedforward: "arc"
    saturation: "clip"
    wheel_radius: 0.02
    wheel_base: 0.05685
    max_wheel_speed: 7.53
    control_period: 0.064
    latency_compensation: 0.0

# ddmr_lti_controller gains: method lbfgs, nominal J = 0.816364, E = 0.650467 m s
# scenario: config/robots/paper/scenario.yaml
# made by: ddmr-synthesize config/robots/paper/scenario.yaml -o config/robots/paper/gains.yaml
# ensemble: cvar J = 13.2865 over 60 members; held-out 200: mean 6.24184, p95 12.6069, worst 21.2782, 0 diverged
# held-out trajectory #0 line v=0.053 m/s
# held-out trajectory #1 arc radius 0.22 m right v=0.068 m/s
# held-out trajectory #2 figure-eight 0.95 x 0.40 m, period 59.1 s
# held-out trajectory #3 spline v~0.058 m/s
# held-out trajectory #4 stop at 15.4 s for 7.8 s v=0.064 m/s
# held-out trajectory #5 line v=0.041 m/s
# held-out trajectory #6 arc radius 0.25 m right v=0.036 m/s
# held-out trajectory #7 figure-eight 0.60 x 0.21 m, period 40.1 s
# held-out trajectory #8 spline v~0.042 m/s
# held-out trajectory #9 stop at 24.5 s for 6.0 s v=0.061 m/s
# held-out trajectory #10 line v=0.044 m/s
# held-out trajectory #11 arc radius 0.32 m left v=0.045 m/s
# held-out trajectory #12 figure-eight 0.89 x 0.31 m, period 55.3 s
# held-out trajectory #13 spline v~0.044 m/s
# held-out trajectory #14 stop at 18.5 s for 7.9 s v=0.039 m/s
# held-out trajectory #15 line v=0.071 m/s
# held-out trajectory #16 arc radius 0.29 m left v=0.042 m/s
# held-out trajectory #17 figure-eight 0.67 x 0.39 m, period 51.6 s
# held-out trajectory #18 spline v~0.050 m/s
# held-out trajectory #19 stop at 23.0 s for 5.3 s v=0.042 m/s
# spectral radius of the nominal loop along the reference: 0.9779
/**:
  ros__parameters:
    gain_matrix: [23.26876077671906, 1.8373189326441435, 0.2932369703623845, 8.935572047274322, 8.939128320172193,
      0.7050331575280869, 23.459488243682923, -0.3606776078434448, -4.550600838252553, -8.568919910411982,
      20.22020542918239, -0.21136939383441267]
    features: "tracking_error_kanayama"
    observed: ["x", "y", "theta"]
    feedforward: "arc"
    saturation: "clip"
    wheel_radius: 0.0205
    wheel_base: 0.052
    max_wheel_speed: 7.0
    control_period: 0.4
    latency_compensation: 0.0

# ddmr_lti_controller gains: method lbfgs, nominal J = 3.39624, E = 0.0953394 m s
# scenario: config/robots/webots_epuck/scenario.yaml
# made by: ddmr-synthesize config/robots/webots_epuck/scenario.yaml -o config/robots/webots_epuck/gains.yaml
# ensemble: cvar J = 68.0977 over 60 members; held-out 200: mean 8.18629, p95 24.0501, worst 38.3636, 0 diverged
# held-out trajectory #0 line v=0.046 m/s
# held-out trajectory #1 arc radius 0.22 m right v=0.060 m/s
# held-out trajectory #2 figure-eight 0.95 x 0.40 m, period 67.5 s
# held-out trajectory #3 spline v~0.051 m/s
# held-out trajectory #4 stop at 5.1 s for 7.8 s v=0.056 m/s
# held-out trajectory #5 line v=0.036 m/s
# held-out trajectory #6 arc radius 0.25 m right v=0.032 m/s
# held-out trajectory #7 figure-eight 0.60 x 0.21 m, period 45.9 s
# held-out trajectory #8 spline v~0.036 m/s
# held-out trajectory #9 stop at 8.2 s for 6.0 s v=0.053 m/s
# held-out trajectory #10 line v=0.039 m/s
# held-out trajectory #11 arc radius 0.32 m left v=0.040 m/s
# held-out trajectory #12 figure-eight 0.89 x 0.31 m, period 63.2 s
# held-out trajectory #13 spline v~0.038 m/s
# held-out trajectory #14 stop at 6.2 s for 7.9 s v=0.034 m/s
# held-out trajectory #15 line v=0.062 m/s
# held-out trajectory #16 arc radius 0.29 m left v=0.037 m/s
# held-out trajectory #17 figure-eight 0.67 x 0.39 m, period 58.9 s
# held-out trajectory #18 spline v~0.043 m/s
# held-out trajectory #19 stop at 7.7 s for 5.3 s v=0.036 m/s
# spectral radius of the nominal loop along the reference: 0.9756
/**:
  ros__parameters:
    gain_matrix: [316.2647560273455, 97.91243609876994, 66.88912464581537, 32.382017656087754, -412.601572255978,
      -15.024219435896033, 122.06578765799301, -149.8070467448647, -12.832495916889561, -23.035678497855592,
      233.96444985779982, 12.070794455201046]
    features: "tracking_error_kanayama"
    observed: ["x", "y", "theta"]
    feedforward: "arc"
    saturation: "clip"
    wheel_radius: 0.02
    wheel_base: 0.05694
    max_wheel_speed: 6.28
    control_period: 0.02
    latency_compensation: 0.0

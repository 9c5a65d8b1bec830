# ddmr-fleet: 50 robots of the epuck2 profile (config/robots/epuck2), 10 per process:
#   ddmr-fleet $(ros2 pkg prefix --share ddmr_lti_controller)/config/fleet/epuck2_50.yaml
# (--robots N runs the first N). Robot k drives the profile's circle moved to its cell
# of a 10 x 5 grid of 1.2 m, from the profile's start offset in that cell, each in its own
# namespace /robot_k and its own odom frame; its simulator seed is k.
fleet:
  profile: epuck2
  robots_per_process: 10
  start_in: 2.0          # [s] after every robot's controller answered its odometry
  duration: 20.0         # [s] of each Path
  max_tracking_error: 0.5  # [m] the divergence guard of each controller
  robots:
    - {namespace: /robot_0, initial_pose: [-0.05, -0.45, 0.2], reference: {shift: [0.0, 0.0]}}
    - {namespace: /robot_1, initial_pose: [1.15, -0.45, 0.2], reference: {shift: [1.2, 0.0]}}
    - {namespace: /robot_2, initial_pose: [2.35, -0.45, 0.2], reference: {shift: [2.4, 0.0]}}
    - {namespace: /robot_3, initial_pose: [3.55, -0.45, 0.2], reference: {shift: [3.6, 0.0]}}
    - {namespace: /robot_4, initial_pose: [4.75, -0.45, 0.2], reference: {shift: [4.8, 0.0]}}
    - {namespace: /robot_5, initial_pose: [5.95, -0.45, 0.2], reference: {shift: [6.0, 0.0]}}
    - {namespace: /robot_6, initial_pose: [7.15, -0.45, 0.2], reference: {shift: [7.2, 0.0]}}
    - {namespace: /robot_7, initial_pose: [8.35, -0.45, 0.2], reference: {shift: [8.4, 0.0]}}
    - {namespace: /robot_8, initial_pose: [9.55, -0.45, 0.2], reference: {shift: [9.6, 0.0]}}
    - {namespace: /robot_9, initial_pose: [10.75, -0.45, 0.2], reference: {shift: [10.8, 0.0]}}
    - {namespace: /robot_10, initial_pose: [-0.05, 0.75, 0.2], reference: {shift: [0.0, 1.2]}}
    - {namespace: /robot_11, initial_pose: [1.15, 0.75, 0.2], reference: {shift: [1.2, 1.2]}}
    - {namespace: /robot_12, initial_pose: [2.35, 0.75, 0.2], reference: {shift: [2.4, 1.2]}}
    - {namespace: /robot_13, initial_pose: [3.55, 0.75, 0.2], reference: {shift: [3.6, 1.2]}}
    - {namespace: /robot_14, initial_pose: [4.75, 0.75, 0.2], reference: {shift: [4.8, 1.2]}}
    - {namespace: /robot_15, initial_pose: [5.95, 0.75, 0.2], reference: {shift: [6.0, 1.2]}}
    - {namespace: /robot_16, initial_pose: [7.15, 0.75, 0.2], reference: {shift: [7.2, 1.2]}}
    - {namespace: /robot_17, initial_pose: [8.35, 0.75, 0.2], reference: {shift: [8.4, 1.2]}}
    - {namespace: /robot_18, initial_pose: [9.55, 0.75, 0.2], reference: {shift: [9.6, 1.2]}}
    - {namespace: /robot_19, initial_pose: [10.75, 0.75, 0.2], reference: {shift: [10.8, 1.2]}}
    - {namespace: /robot_20, initial_pose: [-0.05, 1.95, 0.2], reference: {shift: [0.0, 2.4]}}
    - {namespace: /robot_21, initial_pose: [1.15, 1.95, 0.2], reference: {shift: [1.2, 2.4]}}
    - {namespace: /robot_22, initial_pose: [2.35, 1.95, 0.2], reference: {shift: [2.4, 2.4]}}
    - {namespace: /robot_23, initial_pose: [3.55, 1.95, 0.2], reference: {shift: [3.6, 2.4]}}
    - {namespace: /robot_24, initial_pose: [4.75, 1.95, 0.2], reference: {shift: [4.8, 2.4]}}
    - {namespace: /robot_25, initial_pose: [5.95, 1.95, 0.2], reference: {shift: [6.0, 2.4]}}
    - {namespace: /robot_26, initial_pose: [7.15, 1.95, 0.2], reference: {shift: [7.2, 2.4]}}
    - {namespace: /robot_27, initial_pose: [8.35, 1.95, 0.2], reference: {shift: [8.4, 2.4]}}
    - {namespace: /robot_28, initial_pose: [9.55, 1.95, 0.2], reference: {shift: [9.6, 2.4]}}
    - {namespace: /robot_29, initial_pose: [10.75, 1.95, 0.2], reference: {shift: [10.8, 2.4]}}
    - {namespace: /robot_30, initial_pose: [-0.05, 3.15, 0.2], reference: {shift: [0.0, 3.6]}}
    - {namespace: /robot_31, initial_pose: [1.15, 3.15, 0.2], reference: {shift: [1.2, 3.6]}}
    - {namespace: /robot_32, initial_pose: [2.35, 3.15, 0.2], reference: {shift: [2.4, 3.6]}}
    - {namespace: /robot_33, initial_pose: [3.55, 3.15, 0.2], reference: {shift: [3.6, 3.6]}}
    - {namespace: /robot_34, initial_pose: [4.75, 3.15, 0.2], reference: {shift: [4.8, 3.6]}}
    - {namespace: /robot_35, initial_pose: [5.95, 3.15, 0.2], reference: {shift: [6.0, 3.6]}}
    - {namespace: /robot_36, initial_pose: [7.15, 3.15, 0.2], reference: {shift: [7.2, 3.6]}}
    - {namespace: /robot_37, initial_pose: [8.35, 3.15, 0.2], reference: {shift: [8.4, 3.6]}}
    - {namespace: /robot_38, initial_pose: [9.55, 3.15, 0.2], reference: {shift: [9.6, 3.6]}}
    - {namespace: /robot_39, initial_pose: [10.75, 3.15, 0.2], reference: {shift: [10.8, 3.6]}}
    - {namespace: /robot_40, initial_pose: [-0.05, 4.35, 0.2], reference: {shift: [0.0, 4.8]}}
    - {namespace: /robot_41, initial_pose: [1.15, 4.35, 0.2], reference: {shift: [1.2, 4.8]}}
    - {namespace: /robot_42, initial_pose: [2.35, 4.35, 0.2], reference: {shift: [2.4, 4.8]}}
    - {namespace: /robot_43, initial_pose: [3.55, 4.35, 0.2], reference: {shift: [3.6, 4.8]}}
    - {namespace: /robot_44, initial_pose: [4.75, 4.35, 0.2], reference: {shift: [4.8, 4.8]}}
    - {namespace: /robot_45, initial_pose: [5.95, 4.35, 0.2], reference: {shift: [6.0, 4.8]}}
    - {namespace: /robot_46, initial_pose: [7.15, 4.35, 0.2], reference: {shift: [7.2, 4.8]}}
    - {namespace: /robot_47, initial_pose: [8.35, 4.35, 0.2], reference: {shift: [8.4, 4.8]}}
    - {namespace: /robot_48, initial_pose: [9.55, 4.35, 0.2], reference: {shift: [9.6, 4.8]}}
    - {namespace: /robot_49, initial_pose: [10.75, 4.35, 0.2], reference: {shift: [10.8, 4.8]}}

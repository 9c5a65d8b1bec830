# Parameters of the gain_synthesis node (ddmr_lti_controller.synthesis_node), e.g.
#   ros2 run ddmr_lti_controller gain_synthesis --ros-args --params-file config/gain_synthesis.yaml
#   ros2 service call /gain_synthesis/synthesize std_srvs/srv/Trigger
# Relative paths are resolved against the working directory of the node.
gain_synthesis:
  ros__parameters:
    scenario_file: config/epuck_line.yaml
    gains_file: epuck_line_gains.yaml   # written atomically; give the controller the same path
    method: lbfgs                       # lbfgs | paper_gd | paper_vectorized
    n_starts: 0                         # 0: the scenario's synthesis.n_starts
    controller_node: lti_controller     # its ~/reload_gains is called after a synthesis
    reload_timeout: 5.0                 # [s]

# Parameters of the gain_synthesis node (ddmr_lti_controller.synthesis_node), e.g.
#   ros2 run ddmr_lti_controller gain_synthesis --ros-args --params-file \
#       $(ros2 pkg prefix --share ddmr_lti_controller)/config/params/gain_synthesis.yaml
#   ros2 service call /gain_synthesis/synthesize std_srvs/srv/Trigger
# package://<pkg>/<path> is the file in that package's share directory; ~ is the home folder.
# "/**/gain_synthesis" applies in every namespace; controller_nodes resolve in the node's own.
/**/gain_synthesis:
  ros__parameters:
    scenario_file: "package://ddmr_lti_controller/config/scenarios/epuck_line.yaml"
    gains_file: "~/.ros/ddmr_lti_controller/epuck_line_gains.yaml"   # written atomically
    method: "lbfgs"                     # "lbfgs" | "paper_gd" | "paper_vectorized"
    n_starts: 0                         # 0: the scenario's synthesis.n_starts (default 1024)
    controller_nodes: ["lti_controller"]   # their ~/reload_gains is called after a synthesis
    reload_timeout: 10.0                # [s]

"""
Kinematic e-puck simulator: the plant without ROS and its ROS 2 node ``epuck_sim``.

:class:`Simulator` (:mod:`ddmr_sim.simulator`) steps the model of
:mod:`ddmr_lti_controller.model`; :mod:`ddmr_sim.sim_node` puts it on DDS.

>>> from ddmr_sim import Simulator
"""
from .simulator import Simulator, Tick

__all__ = ["Simulator", "Tick"]

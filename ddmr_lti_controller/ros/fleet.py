"""
Many robots in one process: the ``epuck_sim_fleet`` and ``lti_controller_fleet`` executables.

A fleet process runs a host node (named after the executable) whose read-only parameter
``robots`` lists the robots' namespaces. For each namespace it creates that robot's node
(``epuck_sim`` or ``lti_controller``) in that namespace, so that its topics are those of a
one-robot process started with ``-r __ns:=/robot_7``: ``/robot_7/odom``,
``/robot_7/cmd_vel``. A real robot and a simulated one are then interchangeable per
namespace. All the nodes spin on one executor of one context, so the process is one DDS
participant however many robots it hosts (simple discovery costs grow with the square of
the participants).

Each robot's parameters come from the process's ``--params-file`` as rcl applies them to
the node's full name: a ``/**/epuck_sim:`` block for every robot, then a
``/robot_7/epuck_sim:`` block for one (for a parameter both set, the later block wins).
``-r __ns:=`` and ``-r __node:=`` would rename every node of the process alike, so a
fleet refuses them; ``-r epuck_sim_fleet:__node:=fleet_3`` renames the host alone (then its
``robots`` are under ``/fleet_3:`` in the file).

A robot whose node does not start (a gains file that will not load, an invalid parameter)
is logged with its namespace and left out; the others run, and the process exits with
code 2 when it stops. A fault in a robot's callback runs that robot's fail-safe only
(:func:`.run.fault_owner`).
"""
from __future__ import annotations

from typing import Callable

from .params import FLEET_HOST
from .run import EXIT_BAD_PARAMETER, GuardedNode, StartError, run_nodes


class FleetHost(GuardedNode):
    """
    The host node: declares ``robots`` and starts one robot node per namespace.

    ``make_robot(namespace=ns, **node_kwargs)`` makes a robot's node (``node_kwargs``, e.g.
    a ``context``, go to the host's node too). :attr:`robots` holds the nodes that
    started, :attr:`failed` why the others did not.
    """

    def __init__(self, host: str, make_robot: Callable, robot_node: str, **node_kwargs):
        super().__init__(host, **node_kwargs)
        self.table = FLEET_HOST
        self.add_on_set_parameters_callback(lambda params: self.table.validate(params))
        try:
            self.table.declare(self)
            robots = self.table.values(self)["robots"]
            if robots is None:
                renamed = ("" if self.get_fully_qualified_name() == f"/{host}" else
                           f"; this host is {self.get_fully_qualified_name()}: -r __ns:= or "
                           "-r __node:= without a node name renames every node of the "
                           "process alike, rename the host alone with "
                           f"-r {host}:__node:=NAME")
                raise StartError(f"{host} needs the parameter robots (the namespaces of its "
                                 "robots), e.g. -p robots:=\"['/robot_0', '/robot_1']\" or "
                                 f"a {self.get_fully_qualified_name()}: block of its "
                                 f"--params-file{renamed}")
        except Exception:
            self.destroy_node()
            raise
        #: namespace -> the robot's node, for the robots that started
        self.robots: dict = {}
        #: namespace -> why the robot's node did not start
        self.failed: dict = {}
        for ns in robots:
            try:
                robot = make_robot(namespace=ns, **node_kwargs)
            except Exception as exc:  # noqa: BLE001 - one robot's fault leaves the others
                self.failed[ns] = f"{type(exc).__name__}: {str(exc)[:500]}"
                self.get_logger().error(f"robot {ns}: its {robot_node} did not start and "
                                        f"the robot stays stopped: {self.failed[ns]}")
                continue
            if robot.get_namespace() != ns or robot.get_name() != robot_node:
                renamed = robot.get_fully_qualified_name()
                robot.destroy_node()
                for other in self.robots.values():
                    other.destroy_node()
                self.destroy_node()
                raise StartError(
                    f"the node of robot {ns} became {renamed}: -r __ns:= or -r __node:= "
                    "without a node name renames every node of the process alike; give the "
                    f"robots' namespaces in robots, and rename the host only "
                    f"(-r {host}:__node:=NAME)")
            self.robots[ns] = robot
        self.get_logger().info(
            f"{len(self.robots)} of {len(robots)} robots started ({robot_node} in "
            f"{', '.join(list(self.robots)[:5])}{', ...' if len(self.robots) > 5 else ''})"
            + (f"; not started: {', '.join(self.failed)}" if self.failed else ""))


def run_fleet(host: str, make_robot: Callable, robot_node: str, args=None) -> int:
    """
    Run a fleet process: the host node and a node per robot on one executor.

    Returns 0, or :data:`.run.EXIT_BAD_PARAMETER` when ``robots`` is invalid, when no robot
    started, or (after a clean stop) when some robot did not start.
    """
    def make_nodes():
        fleet = FleetHost(host, make_robot, robot_node)
        if not fleet.robots:
            fleet.destroy_node()
            raise StartError(f"no robot started ({len(fleet.failed)} failed; the log names "
                             "why)")
        return [fleet] + list(fleet.robots.values()), (EXIT_BAD_PARAMETER if fleet.failed
                                                       else 0)

    from rclpy.experimental import EventsExecutor  # rclpy >= 7.1.4 (Jazzy), fleets only

    return run_nodes(host, make_nodes, args, EventsExecutor)

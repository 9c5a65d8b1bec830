"""Setup script of the ``ddmr_lti_controller`` ament_python package."""
import re
from glob import glob

from setuptools import setup

PACKAGE_NAME = "ddmr_lti_controller"


def _from_package_xml(tag: str) -> str:
    """``<tag>`` of package.xml, the one place the version and the maintainer are written."""
    with open("package.xml", encoding="utf-8") as fh:
        match = re.search(rf"<{tag}(?:\s[^>]*)?>([^<]*)</{tag}>", fh.read())
    return match.group(1).strip()


def _maintainer_email() -> str:
    with open("package.xml", encoding="utf-8") as fh:
        return re.search(r'<maintainer email="([^"]+)"', fh.read()).group(1)


#: The robot profiles under config/robots/ (each: scenario, gains, simulator and controller files).
ROBOT_PROFILES = ("epuck2", "webots_epuck", "paper")


def _optional_data_files(patterns):
    """``(install_dir, files)`` pairs for the glob patterns that match at least one file."""
    pairs = []
    for install_dir, pattern in patterns.items():
        files = sorted(glob(pattern))
        if files:
            pairs.append((install_dir, files))
    return pairs


setup(
    name=PACKAGE_NAME,
    version=_from_package_xml("version"),
    packages=[PACKAGE_NAME, f"{PACKAGE_NAME}.ros", f"{PACKAGE_NAME}.tools", "ddmr_sim"],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE_NAME}"]),
        (f"share/{PACKAGE_NAME}", ["package.xml"]),
    ] + _optional_data_files({
        f"share/{PACKAGE_NAME}/config/params": "config/params/*.yaml",
        f"share/{PACKAGE_NAME}/config/scenarios": "config/scenarios/*.yaml",
        f"share/{PACKAGE_NAME}/config/scenarios/suite": "config/scenarios/suite/*.yaml",
        f"share/{PACKAGE_NAME}/config/fleet": "config/fleet/*.yaml",
        **{f"share/{PACKAGE_NAME}/config/robots/{robot}": f"config/robots/{robot}/*.yaml"
           for robot in ROBOT_PROFILES},
    }),
    install_requires=["numpy", "scipy", "pyyaml", "numba", "matplotlib", "rosbags"],
    zip_safe=True,
    maintainer=_from_package_xml("maintainer"),
    maintainer_email=_maintainer_email(),
    description=(
        "LTI trajectory-tracking controller with adjoint-based gain synthesis for a "
        "differential-drive robot, and a kinematic e-puck simulator."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "lti_controller = ddmr_lti_controller.ros.controller_node:main",
            "gain_synthesis = ddmr_lti_controller.ros.synthesis_node:main",
            "epuck_sim = ddmr_sim.sim_node:main",
            "epuck_sim_fleet = ddmr_sim.sim_node:fleet_main",
            "lti_controller_fleet = ddmr_lti_controller.ros.controller_node:fleet_main",
            "ddmr-synthesize = ddmr_lti_controller.tools.cli:synthesize_main",
            "ddmr-evaluate = ddmr_lti_controller.tools.cli:evaluate_main",
            "ddmr-demo = ddmr_lti_controller.tools.demo:main",
            "ddmr-trigger = ddmr_lti_controller.tools.trigger:main",
            "ddmr-reference = ddmr_lti_controller.tools.reference:main",
            "ddmr-record = ddmr_lti_controller.tools.record:main",
            "ddmr-plot = ddmr_lti_controller.tools.plot_run:main",
            "ddmr-fleet = ddmr_lti_controller.tools.fleet:main",
            "ddmr-discovery-server = ddmr_lti_controller.tools.discovery:main",
        ],
    },
)

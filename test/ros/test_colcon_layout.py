"""
The package builds with colcon into the layout ``ros2 run`` / launch files expect.

The build runs on a clean copy of the package (no .venv, .git or build outputs), so
it is independent of whatever else lies in the work tree.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent.parent
PACKAGE = "ddmr_lti_controller"
EXECUTABLES = ("lti_controller", "gain_synthesis", "epuck_sim", "lti_controller_fleet",
               "epuck_sim_fleet")
#: Command-line tools the README runs with ``ros2 run`` too.
TOOLS = ("ddmr-synthesize", "ddmr-evaluate", "ddmr-demo", "ddmr-trigger", "ddmr-reference",
         "ddmr-record", "ddmr-plot", "ddmr-fleet", "ddmr-discovery-server")

# Top-level entries of the work tree that are not part of the package sources.
_SKIP_TOP = {".venv", ".git", ".ci", "build", "install", "log", "bench", "test",
             ".pytest_cache", ".hypothesis"}
_SKIP_ANY = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")


def _find_colcon() -> str | None:
    beside = Path(sys.executable).with_name("colcon")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("colcon")


def _copy_package(dest: Path) -> None:
    dest.mkdir(parents=True)
    for entry in REPO.iterdir():
        if entry.name in _SKIP_TOP:
            continue
        if entry.is_dir():
            shutil.copytree(entry, dest / entry.name, ignore=_SKIP_ANY)
        else:
            shutil.copy2(entry, dest / entry.name)


@pytest.fixture(scope="module")
def install_dir(tmp_path_factory) -> Path:
    colcon = _find_colcon()
    if colcon is None:
        pytest.skip("colcon not found (install requirements.txt)")
    work = tmp_path_factory.mktemp("colcon")
    _copy_package(work / "src" / PACKAGE)
    env = dict(os.environ, COLCON_HOME=str(work / "colcon_home"))
    cmd = [colcon, "--log-base", str(work / "log"), "build",
           "--base-paths", str(work / "src"),
           "--build-base", str(work / "build"),
           "--install-base", str(work / "install"),
           "--event-handlers", "console_direct-"]
    proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout}\n{proc.stderr}"
    assert f"Finished <<< {PACKAGE}" in proc.stdout, proc.stdout
    return work / "install"


@pytest.mark.parametrize("exe", EXECUTABLES + TOOLS)
def test_executables_installed_under_lib(install_dir, exe):
    path = install_dir / PACKAGE / "lib" / PACKAGE / exe
    assert path.is_file(), f"missing {path}"
    assert os.access(path, os.X_OK), f"not executable: {path}"


def test_ament_index_marker_and_package_xml(install_dir):
    share = install_dir / PACKAGE / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").is_file()


def test_python_packages_installed(install_dir):
    site = install_dir / PACKAGE / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    site = site / "site-packages"
    assert (site / PACKAGE / "model.py").is_file()
    assert (site / PACKAGE / "ros" / "controller_node.py").is_file()
    assert (site / PACKAGE / "tools" / "cli.py").is_file()
    assert (site / "ddmr_sim" / "sim_node.py").is_file()


def test_config_files_installed(install_dir):
    configs = sorted(p.relative_to(REPO / "config") for p in (REPO / "config").rglob("*.yaml"))
    assert len(configs) >= 9
    installed = install_dir / PACKAGE / "share" / PACKAGE / "config"
    for name in configs:
        assert (installed / name).is_file(), f"config/{name} not installed"


# What `ros2 run ddmr_lti_controller <exe> ARGS` does after `source install/setup.bash`:
# find the package prefix in the ament index (AMENT_PREFIX_PATH, set by setup.bash) and
# execute <prefix>/lib/ddmr_lti_controller/<exe> ARGS. ros2cli is not on these registries,
# so the same resolution is done here with ament_index_python, in a bash that sourced the
# README's setup file.
ROS2_RUN = ("""
set -e
source "$1/setup.bash"
prefix=$(python3 -c 'from ament_index_python.packages import get_package_prefix as p; """
            """print(p("ddmr_lti_controller"))')
share=$(python3 -c 'from ament_index_python.packages import get_package_share_directory as s; """
            """print(s("ddmr_lti_controller"))')
echo "prefix=$prefix"
echo "share=$share"
shift
exe=$1; shift
exec "$prefix/lib/ddmr_lti_controller/$exe" "$@"
""")


def test_readme_source_line_and_ros2_run_resolution(install_dir, tmp_path):
    """
    ``source install/setup.bash`` (the README's line) exists and makes the package resolvable.

    The executable found there starts from the installed parameter file, reads
    the installed scenario through ``package://`` and answers ``~/synthesize``.
    """
    from ros_helpers import BIN, NodeProcess, ros_env, run_tool

    assert (install_dir / "setup.bash").is_file(), "colcon-bash did not write install/setup.bash"
    home = tmp_path / "home"
    home.mkdir()
    env = ros_env(home, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("AMENT_PREFIX_PATH", None)
    script = tmp_path / "ros2_run.sh"
    script.write_text(ROS2_RUN)
    ns = f"/colcon_{os.getpid()}"
    share = install_dir / PACKAGE / "share" / PACKAGE
    node = NodeProcess(["bash", script, install_dir, "gain_synthesis", "--ros-args",
                        "--params-file", share / "config" / "params" / "gain_synthesis.yaml",
                        "-r", f"__ns:={ns}"],
                       env, tmp_path / "gain_synthesis.log", cwd=str(tmp_path))
    try:
        out = node.wait_for("ready")
        assert f"prefix={install_dir / PACKAGE}" in out and f"share={share}" in out, out
        # the installed code resolves package:// to the installed share directory
        assert f"(= {share / 'config' / 'scenarios' / 'epuck_line.yaml'})" in out, out
        call = run_tool([os.path.join(BIN, "ddmr-trigger"), f"{ns}/gain_synthesis/synthesize",
                         "--timeout", "180"], env, timeout=240, cwd=str(tmp_path))
        assert call.returncode == 0 and call.stdout.startswith("success: true"), \
            call.stdout + call.stderr + node.output()[-2000:]
        written = home / ".ros" / "ddmr_lti_controller" / "epuck_line_gains.yaml"
        assert written.is_file()
        assert node.stop() == 0, node.output()[-2000:]
        assert "Traceback" not in node.output()
    finally:
        node.kill()

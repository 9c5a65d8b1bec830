"""The package builds with colcon into the layout ``ros2 run`` / launch files expect.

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

REPO = Path(__file__).resolve().parent.parent
PACKAGE = "ddmr_lti_controller"
EXECUTABLES = ("lti_controller", "gain_synthesis", "epuck_sim")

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


@pytest.mark.parametrize("exe", EXECUTABLES)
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
    assert (site / "ddmr_sim" / "sim_node.py").is_file()


def test_config_files_installed(install_dir):
    configs = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    installed = install_dir / PACKAGE / "share" / PACKAGE / "config"
    for name in configs:
        assert (installed / name).is_file(), f"config/{name} not installed"

"""
Files the package ships, and the path forms that parameters accept.

A path parameter (``scenario_file``, ``gains_file``) may be

* ``package://<package>/<relative path>``: a file in that package's share
  directory, as ROS resolves mesh and camera-info URLs. For this package the
  share directory is the one of the running code (the source checkout for an
  editable install, ``<prefix>/share/ddmr_lti_controller`` for a colcon or pip
  install), so the shipped parameter files can name the shipped scenarios
  wherever the package is installed;
* ``~/...``: relative to the user's home (the default gains file lives in
  ``~/.ros/ddmr_lti_controller/``, beside the other files ROS writes);
* any other path: used as given (relative paths are relative to the node's
  working directory).

Nothing here imports rclpy.
"""
from __future__ import annotations

import os

PACKAGE = "ddmr_lti_controller"
URL_SCHEME = "package://"


class ResourceError(ValueError):
    """A path parameter cannot be used: no such package, or a link out of its folder."""


def _declares_package(folder: str, name: str) -> bool:
    """Return True if ``folder/package.xml`` exists and declares package ``name``."""
    path = os.path.join(folder, "package.xml")
    try:
        with open(path, encoding="utf-8") as fh:
            return f"<name>{name}</name>" in fh.read()
    except OSError:
        return False


def share_directory(package: str = PACKAGE) -> str:
    """
    Return the share directory of ``package``.

    For this package: the source checkout that holds the running code (editable
    install), else ``<prefix>/share/<package>`` of the prefix the code is installed
    in, else the ament index. For another package: the ament index.

    Raises
    ------
    ResourceError
        If the package cannot be found.

    """
    if package == PACKAGE:
        here = os.path.dirname(os.path.abspath(__file__))
        source = os.path.dirname(here)
        if _declares_package(source, package):
            return source
        # <prefix>/lib/pythonX.Y/site-packages/<package>/resources.py -> <prefix>/share/<package>
        prefix = os.path.dirname(os.path.dirname(os.path.dirname(source)))
        installed = os.path.join(prefix, "share", package)
        if _declares_package(installed, package):
            return installed
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # pragma: no cover - ament_index_python comes with rclpy
        raise ResourceError(
            f"package {package!r} not found (ament_index_python missing)") from None
    try:
        return get_package_share_directory(package)
    except (PackageNotFoundError, OSError, ValueError, LookupError) as exc:
        raise ResourceError(f"package {package!r} not found: {exc}") from None


def resolve_path(value: str) -> str:
    """
    Return the file system path of a path parameter (see the module docstring).

    Raises
    ------
    ResourceError
        For a malformed ``package://`` URL or an unknown package.

    """
    value = str(value)
    if value.startswith(URL_SCHEME):
        rest = value[len(URL_SCHEME):]
        package, _, relative = rest.partition("/")
        if not package or not relative:
            raise ResourceError(f"{value!r}: expected package://<package>/<path>")
        return os.path.join(share_directory(package), relative)
    return os.path.expanduser(value)


def scenario_path(name: str = "epuck_line.yaml") -> str:
    """
    Return a shipped scenario, ``<share>/config/scenarios/<name>``.

    The default is the paper's Sec. IV.
    """
    return os.path.join(share_directory(), "config", "scenarios", name)


def params_path(name: str) -> str:
    """Return a shipped node parameter file, ``<share>/config/params/<name>``."""
    return os.path.join(share_directory(), "config", "params", name)


def confined_path(path: str, parameter: str) -> str:
    """
    Return ``path`` if the file it names lies in the folder that ``path`` names.

    The nodes read and write only the files their operator chose at start, and their
    path parameters are read-only. What could still redirect them is a symbolic link
    put in place of such a file: ``path`` is therefore resolved (every link followed,
    ``..`` collapsed) and must stay inside the resolved folder of ``path`` itself. A link
    to a sibling file in the same folder is accepted; one that leaves the folder is
    refused before anything is opened. A file that does not exist yet passes.

    Raises
    ------
    ResourceError
        Naming ``parameter`` and the kind of failure (never the target's contents).

    """
    absolute = os.path.abspath(path)
    folder = os.path.realpath(os.path.dirname(absolute))
    target = os.path.realpath(absolute)
    if os.path.commonpath([folder, target]) != folder:
        raise ResourceError(f"{parameter}: {path} is a symbolic link to a file outside its "
                            "folder; refused")
    return path


def resolve_confined(value: str, parameter: str) -> str:
    """:func:`resolve_path` of a path parameter, then :func:`confined_path` of the result."""
    return confined_path(resolve_path(value), parameter)

"""
The public Python API: the names of ``__all__``, and the docs' example, run.

* every name in ``ddmr_lti_controller.__all__`` and ``ddmr_sim.__all__`` is importable
  from the package, and importing the package loads none of its modules until a name is
  used;
* the "Use from Python" page (``docs/python.md``) runs as written, and its loop of the
  controller core and the simulated robot ends where the offline rollout of the same K
  ends (the two share the one model).
"""
from __future__ import annotations

import os
import re

import numpy as np

import ddmr_lti_controller
import ddmr_sim
from ddmr_lti_controller.rollout import simulate
from helpers import REPO
from test_layering import modules_loaded_by

PAGE = os.path.join(REPO, "docs", "python.md")


def test_every_public_name_is_importable_from_its_package():
    for package in (ddmr_lti_controller, ddmr_sim):
        assert package.__all__ == sorted(set(package.__all__))
        for name in package.__all__:
            assert getattr(package, name) is not None, (package.__name__, name)
    from ddmr_lti_controller import (ControllerCore, Gains, SynthesisResult,  # noqa: F401
                                     load_scenario, synthesize)
    from ddmr_sim import Simulator  # noqa: F401


def test_importing_the_package_loads_no_module_of_it():
    loaded = modules_loaded_by("import ddmr_lti_controller")
    assert not [m for m in loaded if m.startswith("ddmr_lti_controller.")]


def test_the_python_page_runs_and_its_loop_ends_where_the_rollout_ends(capsys):
    with open(PAGE, encoding="utf-8") as fh:
        blocks = re.findall(r"```python\n(.*?)```", fh.read(), flags=re.S)
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], PAGE, "exec"), namespace)  # noqa: S102 - the page's own example
    assert "J = " in capsys.readouterr().out
    result, robot = namespace["result"], namespace["robot"]
    offline = simulate(result.problem, result.K).states
    np.testing.assert_allclose(robot.q, np.reshape(offline, (-1, 3))[-1], rtol=0, atol=1e-9)

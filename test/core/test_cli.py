"""ddmr-synthesize / ddmr-evaluate end to end (in-process and as installed scripts)."""
import json
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from ddmr_lti_controller.tools.cli import evaluate_main, synthesize_main
from helpers import PAPER

CONFIG = PAPER
KEYS = {"J", "initial_J", "E", "final_position_error", "max_wheel_speed", "K", "features",
        "method", "iterations", "rollouts", "wall_s", "converged", "cost_history"}


def test_synthesize_json_and_evaluate_recompute_J_exactly(tmp_path, capsys):
    gains = tmp_path / "gains.yaml"
    plot = tmp_path / "fig3.png"
    assert synthesize_main([CONFIG, "-o", str(gains), "--json", "--plot", str(plot)]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert KEYS <= set(summary)
    assert err == ""  # stderr is not a terminal: no progress output at all
    assert plot.stat().st_size > 10_000
    assert evaluate_main([CONFIG, "--gains", str(gains), "--json"]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["J"] == summary["J"]  # bit-identical: same K, same rollout
    assert evaluated["E"] == summary["E"]
    params = yaml.safe_load(gains.read_text())["/**"]["ros__parameters"]
    assert len(params["gain_matrix"]) == 6 and params["features"] == "pose"


def test_bad_scenario_exit_code_2_and_nothing_written(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    doc = yaml.safe_load(open(CONFIG))
    doc["weights"]["Q"] = [40, 40]
    bad.write_text(yaml.safe_dump(doc))
    out_file = tmp_path / "gains.yaml"
    assert synthesize_main([str(bad), "-o", str(out_file)]) == 2
    err = capsys.readouterr().err
    assert "weights.Q: expected 3 numbers" in err
    assert not out_file.exists()


def test_evaluate_rejects_bad_gains(tmp_path, capsys):
    g = tmp_path / "g.yaml"
    g.write_text("lti_controller: {ros__parameters: {features: pose, gain_matrix: [1, 2]}}\n")
    assert evaluate_main([CONFIG, "--gains", str(g)]) == 2
    assert "has 2 values" in capsys.readouterr().err


def test_paper_method_from_the_command_line(tmp_path, capsys):
    doc = yaml.safe_load(open(CONFIG))
    doc["synthesis"] = {"method": "paper_gd", "max_iterations": 20}
    sc = tmp_path / "s.yaml"
    sc.write_text(yaml.safe_dump(doc))
    assert synthesize_main([str(sc), "--json", "--quiet"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["method"] == "paper_gd" and s["iterations"] == 20 and len(s["cost_history"]) == 21


def test_installed_script_runs(tmp_path):
    exe = shutil.which("ddmr-synthesize", path=os.path.dirname(sys.executable))
    if exe is None:
        pytest.skip("ddmr-synthesize is not installed next to this interpreter")
    proc = subprocess.run([exe, "/nonexistent.yaml"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "cannot read" in proc.stderr


def test_progress_is_one_updating_line_on_a_terminal(tmp_path):
    """
    On a terminal the progress is one line rewritten with carriage returns.

    It is ended by a newline before the summary; ``--quiet`` prints none.
    """
    import pty
    import select

    exe = shutil.which("ddmr-synthesize", path=os.path.dirname(sys.executable))
    if exe is None:
        pytest.skip("ddmr-synthesize is not installed next to this interpreter")
    doc = yaml.safe_load(open(CONFIG))
    doc["duration"] = 8.0
    doc["synthesis"] = {"n_starts": 2, "ensemble": "none"}
    sc = tmp_path / "s.yaml"
    sc.write_text(yaml.safe_dump(doc))
    outputs = {}
    for quiet in (False, True):
        master, slave = pty.openpty()
        proc = subprocess.Popen([exe, str(sc), "--json"] + (["--quiet"] if quiet else []),
                                stdout=subprocess.PIPE, stderr=slave, text=False)
        os.close(slave)
        chunks = []
        while True:
            ready, _, _ = select.select([master], [], [], 60.0)
            if not ready:
                break
            try:
                data = os.read(master, 4096)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        out, _ = proc.communicate(timeout=60)
        os.close(master)
        assert proc.returncode == 0
        json.loads(out)  # stdout is the summary alone
        outputs[quiet] = b"".join(chunks).decode()
    progress = outputs[False]
    assert progress.count("\r") >= 2, progress  # rewritten in place, more than once
    assert progress.count("\n") == 1 and progress.endswith("\n"), repr(progress[-200:])
    assert "iteration" in progress and "J = " in progress
    assert outputs[True] == ""

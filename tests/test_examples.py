"""The example scripts run as their docstrings say (issue 19, items 6 and b), each at a tiny budget.

Every ``examples/*.py`` must have a test here that runs it, marked with ``@runs_example("name.py")``:
``test_every_example_is_run`` fails when a script is added without one (or a test names a script that is gone).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(p.name for p in (ROOT / "examples").glob("*.py"))
COVERED: set[str] = set()


def runs_example(script: str) -> Callable:
    """Mark a test as the one that runs ``examples/<script>`` (what ``test_every_example_is_run`` checks)."""

    def mark(test: Callable) -> Callable:
        COVERED.add(script)
        return test

    return mark


def _run(tmp_path: Path, script: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"examples/{script} {' '.join(args)}: exit {proc.returncode}\n{proc.stderr[-3000:]}"
    return proc


def test_every_example_is_run():
    missing = sorted(set(EXAMPLES) - COVERED)
    assert not missing, f"examples without a test that runs them (add one here, @runs_example): {missing}"
    assert COVERED <= set(EXAMPLES), f"tests for examples that no longer exist: {sorted(COVERED - set(EXAMPLES))}"


@runs_example("evaluate_zip.py")
def test_evaluate_zip_judges_a_team_folder_at_the_tasks_horizon(tmp_path):
    # it used to set a 50-step horizon silently, so the shipped (lifting) team scored 0/1
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", tmp_path / "aen_td3")
    proc = _run(tmp_path, "evaluate_zip.py", str(tmp_path / "aen_td3" / "team"))
    assert "1/1 (100%)" in proc.stdout, proc.stdout


@pytest.mark.slow
def test_evaluate_zip_without_arguments_trains_and_evaluates_a_bare_zip(tmp_path):
    # no checkpoints/ in this folder: the script trains a tiny TD3 run and evaluates its model.zip
    proc = _run(tmp_path, "evaluate_zip.py")
    assert "runs/example_eval/model.zip" in proc.stdout, proc.stdout
    assert (tmp_path / "runs" / "example_eval" / "run.json").is_file()


@runs_example("finetune_tight_delta.py")
def test_finetune_example_runs_on_a_team_run(tmp_path):
    # it ended with FileNotFoundError: .../model.zip.zip on a team run (no model.zip there)
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", tmp_path / "aen_td3")
    proc = _run(tmp_path, "finetune_tight_delta.py", str(tmp_path / "aen_td3"), "--timesteps", "20")
    assert "deltas seen per episode:" in proc.stdout


@runs_example("train_centralized_td3.py")
def test_train_centralized_td3_example(tmp_path):
    proc = _run(tmp_path, "train_centralized_td3.py", "--timesteps", "60", "--out", "runs/td3")
    assert "runs/td3: final pot height" in proc.stdout, proc.stdout
    assert (tmp_path / "runs" / "td3" / "model.zip").is_file()


@runs_example("train_aen_td3_team.py")
def test_train_aen_td3_team_example(tmp_path):
    proc = _run(tmp_path, "train_aen_td3_team.py", "--timesteps", "60", "--out", "runs/team")
    assert re.search(r"by hand: [1-9]\d* episodes", proc.stdout), proc.stdout
    assert (tmp_path / "runs" / "team" / "team" / "manifest.json").is_file()

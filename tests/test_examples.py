"""The example scripts run as their docstrings say (reported broken: issue 19, item 6)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path: Path, script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)


def test_evaluate_zip_judges_a_team_folder_at_the_tasks_horizon(tmp_path):
    # it used to set a 50-step horizon silently, so the shipped (lifting) team scored 0/1
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", tmp_path / "aen_td3")
    proc = _run(tmp_path, "evaluate_zip.py", str(tmp_path / "aen_td3" / "team"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "1/1 (100%)" in proc.stdout, proc.stdout


def test_finetune_example_runs_on_a_team_run(tmp_path):
    # it ended with FileNotFoundError: .../model.zip.zip on a team run (no model.zip there)
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", tmp_path / "aen_td3")
    proc = _run(tmp_path, "finetune_tight_delta.py", str(tmp_path / "aen_td3"), "--timesteps", "20")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "deltas seen per episode:" in proc.stdout

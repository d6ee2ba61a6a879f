"""Distributed tuning: two ``python -m sb3_aen.zoo train -optimize`` worker processes share one Optuna study.

Each worker runs one tiny trial of ``aen_td3`` on the fast cooperative lift, with the default hyperparameter
file (the preset ``sb3_aen/presets/aen_td3.yml``, no ``--conf-file``); both write to the same storage: a journal file
(``*.log``, rl-zoo3 opens it as ``optuna.storages.JournalStorage``) or an RDB URL (sqlite here; PostgreSQL
works the same across machines, see docs/zoo.md).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("rl_zoo3")

REPO = Path(__file__).resolve().parents[1]


def _worker(tmp_path: Path, storage: str, seed: int) -> subprocess.Popen:
    # fmt: off
    cmd = [
        sys.executable, "-m", "sb3_aen.zoo", "train", "--algo", "aen_td3", "--env", "sb3_aen/CooperativeLift-v0",
        "-f", str(tmp_path / "logs"), "-n", "60", "-params", "learning_starts:30", "buffer_size:5000",
        "-optimize", "--n-trials", "1", "--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "tpe",
        "--pruner", "median", "--storage", storage, "--study-name", "shared", "--seed", str(seed),
        "--num-threads", "1", "--no-optim-plots",
    ]
    # fmt: on
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.parametrize("kind", ["journal", "sqlite"])
def test_two_workers_share_one_study(tmp_path: Path, kind: str):
    if kind == "journal":
        path = tmp_path / "studies" / "shared.log"
        storage_arg = str(path)

        def open_storage():
            return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    else:
        storage_arg = f"sqlite:///{tmp_path / 'shared.db'}"

        def open_storage():
            return storage_arg

        # An RDB study is created once before the workers start (docs/zoo.md): two processes creating
        # the schema of a fresh database at the same moment can collide.
        optuna.create_study(storage=storage_arg, study_name="shared", direction="maximize")

    workers = [_worker(tmp_path, storage_arg, seed) for seed in (11, 12)]
    outputs = [w.communicate(timeout=300)[0] for w in workers]
    for w, out in zip(workers, outputs):
        assert w.returncode == 0, out[-3000:]
        assert "Number of finished trials:" in out

    study = optuna.load_study(study_name="shared", storage=open_storage())
    finished = study.get_trials(states=(optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED))
    assert len(finished) == 2
    assert len({t.number for t in finished}) == 2
    assert study.direction == optuna.study.StudyDirection.MAXIMIZE

"""`sb3-aen plot` on the TensorBoard logs of a team trained in Python on one's own env (issue 39 item 4)."""

from __future__ import annotations

import pytest
import torch as th

from sb3_aen.cli import main
from sb3_aen.multiagent import make_team
from sb3_aen.workflows.runs import RunError
from sb3_aen.workflows.tensorboard_plots import event_folders, plot_tensorboard, read_scalars
from tests.test_export_any_team import RenamedCooperativeEnv

pytest.importorskip("tensorboard")
th.set_num_threads(1)
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tb_folder(tmp_path_factory):
    logs = tmp_path_factory.mktemp("logs") / "tb"
    env = RenamedCooperativeEnv(horizon=10)
    team = make_team(env, "AENTD3", seed=0, learning_starts=20, batch_size=16, buffer_size=500,
                     policy_kwargs={"net_arch": [16]}, tensorboard_log=str(logs))
    team.learn(200, log_interval=1)
    env.close()
    return logs


def test_the_coordinators_logs_are_read_per_agent(tb_folder):
    folders = event_folders(tb_folder)
    assert [f.name for f in folders] == ["run_a_1", "run_b_1"]  # <tb_log_name>_<agent>_<n>
    scalars = read_scalars(folders[0])
    steps, values = scalars["rollout/ep_rew_mean"]
    assert len(values) == len(steps)
    assert len(steps) >= 10 and steps == sorted(steps) and "train/critic_loss" in scalars


def test_plot_draws_any_teams_logs_and_refuses_what_it_cannot(tb_folder, tmp_path, capsys):
    out = tmp_path / "figures"
    assert main(["plot", str(tb_folder), "--out", str(out)]) == 0
    figure = out / "tensorboard_scalars.png"
    assert figure.read_bytes()[:8] == PNG and "written:" in capsys.readouterr().out
    assert main(["plot", str(tb_folder), "--out", str(out)]) == 2  # an earlier figure is kept without --overwrite
    assert "pass --overwrite" in capsys.readouterr().err
    written = plot_tensorboard([tb_folder], out, tags=["train/actor_loss"], smooth=3, overwrite=True)
    assert written == [figure]
    with pytest.raises(RunError, match="--tags nope: not in the logs"):
        plot_tensorboard([tb_folder], out, tags=["nope"], overwrite=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["plot", str(empty), "--out", str(tmp_path / "f2")]) == 2
    assert "neither a run folder (run.json) nor a folder of TensorBoard logs" in capsys.readouterr().err

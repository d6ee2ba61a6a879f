"""The shipped teams inside the package (``pretrained:aen_td3``, ``pretrained:td3``) and ``share --policy-only``
(issue 39 item 2)."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest
import torch as th

from sb3_aen import AENTD3, Coordinator, pretrained
from sb3_aen.cli import main as cli_main
from sb3_aen.td3 import TD3
from tests.benchmark_modules import ROOT

th.set_num_threads(1)
CHECKPOINTS = ROOT / "checkpoints"
ZIPS = {"aen_td3": ["team/left.zip", "team/right.zip"], "td3": ["model.zip"]}


def _policy_state(zip_path: Path) -> dict:
    with zipfile.ZipFile(zip_path) as z:
        return th.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)


def _optimizer_states(zip_path: Path) -> dict[str, dict]:
    with zipfile.ZipFile(zip_path) as z:
        return {n: th.load(io.BytesIO(z.read(n)), map_location="cpu", weights_only=True)
                for n in z.namelist() if n.endswith("optimizer.pth")}


def test_the_package_ships_policy_only_copies_of_the_checkouts_teams():
    assert pretrained.names() == ["aen_td3", "td3"]
    for name, zips in ZIPS.items():
        folder = pretrained.path(f"pretrained:{name}")
        assert json.loads((folder / "run.json").read_text())["policy_only"] is True
        assert not any((folder / part).exists() for part in ("best", "snapshots", "tb"))
        for member in zips:
            shipped, full = folder / member, CHECKPOINTS / name / member
            assert shipped.stat().st_size < 0.6 * full.stat().st_size  # no optimizer moments
            assert all(state["state"] == {} for state in _optimizer_states(shipped).values())
            want, have = _policy_state(full), _policy_state(shipped)
            assert want.keys() == have.keys() and all(th.equal(want[k], have[k]) for k in want)


def test_share_policy_only_keeps_the_weights_and_a_loadable_model(tmp_path):
    assert cli_main(["share", str(CHECKPOINTS / "aen_td3"), "--out", str(tmp_path / "copy"), "--policy-only"]) == 0
    copy = tmp_path / "copy"
    full, slim = AENTD3.load(CHECKPOINTS / "aen_td3" / "team" / "left.zip"), AENTD3.load(copy / "team" / "left.zip")
    obs = th.zeros(4, *full.observation_space.shape)
    with th.no_grad():
        assert th.equal(full.actor(obs), slim.actor(obs))
    assert slim.actor.optimizer.state_dict()["state"] == {}  # a fresh optimizer: a fine-tune starts it anew
    assert slim.learning_rate == full.learning_rate


def test_pretrained_names_work_where_a_run_folder_does(tmp_path, capsys):
    from sb3_aen.envs.two_arm_lift import parallel_env

    before = sorted(p.name for p in pretrained.path("aen_td3").rglob("*"))
    assert cli_main(["evaluate", "pretrained:td3", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "1/1 (100%)" in out and "not written (a shipped team inside the installed package is read-only" in out
    assert sorted(p.name for p in pretrained.path("aen_td3").rglob("*")) == before  # nothing written into the package
    assert cli_main(["evaluate", "pretrained:td3", "--episodes", "1", "--json", str(tmp_path / "e.json")]) == 0
    assert json.loads((tmp_path / "e.json").read_text())["successes"] == 1
    with pytest.raises(SystemExit):
        cli_main(["evaluate", "pretrained:aen_td4"])
    assert "no pretrained team 'aen_td4' (there are: pretrained:aen_td3, pretrained:td3)" in capsys.readouterr().err

    env = parallel_env(shared_features="height,tilt,gap", physics="fast")
    try:
        team = Coordinator.load("pretrained:aen_td3", env=env, load_replay_buffers=False)
        assert sorted(team.models) == ["left", "right"] and team.models["left"].actor_view == "local"
    finally:
        env.close()
    assert isinstance(TD3.load(pretrained.path("td3") / "model.zip"), TD3)

"""Export of a team on one's own env (agents not named left/right): `sb3-aen export TEAM` and
``export_team(TEAM, ...)`` take the folder ``Coordinator.save`` wrote, agree on ``fields``, and the graphs they
write run in onnxruntime and act as the team does (issue 39, item 3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from sb3_aen.cli import main
from sb3_aen.envs.cooperative import CooperativeLiftEnv
from sb3_aen.export import ExportError, export_team
from sb3_aen.multiagent import make_team

ort = pytest.importorskip("onnxruntime")
th.set_num_threads(1)


class RenamedCooperativeEnv(CooperativeLiftEnv):
    """The cooperative bar-lift with agents ``a`` and ``b``: a team no left/right convention describes."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.possible_agents = ["a", "b"]
        self._obs_spaces = {a: self._obs_space for a in self.possible_agents}
        self._act_spaces = {a: self._act_space for a in self.possible_agents}
        self.observation_spaces = dict(self._obs_spaces)
        self.action_spaces = dict(self._act_spaces)


@pytest.fixture(scope="module")
def team_and_folder(tmp_path_factory):
    env = RenamedCooperativeEnv(horizon=10)
    team = make_team(env, "AENTD3", seed=0, learning_starts=20, batch_size=16, buffer_size=500,
                     policy_kwargs={"net_arch": [16]})
    team.learn(40)
    folder = team.save(tmp_path_factory.mktemp("runs") / "team")
    assert sorted(p.name for p in folder.glob("*.zip")) == ["a.zip", "b.zip"]
    return team, env, folder


def _check_export_acts_as_the_team(out, team, env) -> None:
    """Every agent's graph, run by onnxruntime on its view of a few real steps, gives the team's deterministic action."""
    manifest = json.loads((out / "manifest.json").read_text())
    assert [p["name"] for p in manifest["policies"]] == ["a", "b"]
    sessions = {p["name"]: ort.InferenceSession(str(out / p["onnx"]), providers=["CPUExecutionProvider"])
                for p in manifest["policies"]}
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        shared = env.shared_observation()
        actions = team.predict(obs, deterministic=True, shared_obs=shared)
        for agent, session in sessions.items():
            view = team.specs[agent].observation(obs, shared).astype(np.float32)[None]
            got = session.run(None, {"obs": view})[0][0]
            np.testing.assert_allclose(got, actions[agent], atol=1e-5)
        obs, *_ = env.step(actions)


@pytest.mark.parametrize("fields", [[], ["--fields", "generic"], ["--fields", "auto"]])
def test_the_cli_exports_a_team_folder_of_any_agent_names(team_and_folder, tmp_path, capsys, fields):
    team, env, folder = team_and_folder
    out = tmp_path / "x"
    assert main(["export", str(folder), "--out", str(out), *fields]) == 0, capsys.readouterr().err
    assert "exported a, b" in capsys.readouterr().out
    _check_export_acts_as_the_team(out, team, env)


@pytest.mark.parametrize("fields", ["generic", None, "auto"])
def test_export_team_takes_the_team_folder_and_the_clis_fields(team_and_folder, tmp_path, fields):
    team, env, folder = team_and_folder
    out = export_team(folder, tmp_path / "x", fields=fields)
    _check_export_acts_as_the_team(out, team, env)
    # the members given by hand, as before
    out = export_team({"a": folder / "a.zip", "b": folder / "b.zip"}, tmp_path / "y", fields=fields)
    _check_export_acts_as_the_team(out, team, env)


def test_one_agent_zip_of_a_team_names_the_way_out(team_and_folder, tmp_path, capsys):
    _, _, folder = team_and_folder
    # alone, one agent of a two-agent team is not a controller: refused, naming the team folder to export instead
    assert main(["export", str(folder / "a.zip"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "agent 'a' of the team" in err[0] and f"sb3-aen export {folder}" in err[0], err
    # --fields generic exports it alone, under its agent's name
    assert main(["export", str(folder / "a.zip"), "--out", str(tmp_path / "g"), "--fields", "generic"]) == 0
    manifest = json.loads((tmp_path / "g" / "manifest.json").read_text())
    assert [p["name"] for p in manifest["policies"]] == ["a"]
    # Python: a zip exported under another agent's name says which name is its own and how to export the team
    with pytest.raises(ExportError, match=r"the model of agent 'a'.*export it as 'a'.*or export the team folder"):
        export_team({"team": folder / "a.zip"}, tmp_path / "p", fields="generic")


def test_fields_outside_the_documented_ones_are_refused_in_python_as_in_the_cli(team_and_folder, tmp_path):
    _, _, folder = team_and_folder
    with pytest.raises(ExportError, match="fields must be 'auto', 'two_arm_lift', 'generic'"):
        export_team(folder, tmp_path / "x", fields="lift")
    with pytest.raises(ExportError, match="not a team checkpoint"):
        export_team(tmp_path, tmp_path / "y")

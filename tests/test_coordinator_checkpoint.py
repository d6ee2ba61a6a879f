"""Team checkpoints (sb3_aen.multiagent.team_checkpoint): the on-disk format, its round trip, and old checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_aen.envs.cooperative import CooperativeLiftEnv, parallel_env
from sb3_aen.multiagent import Coordinator, make_team
from sb3_aen.multiagent import team_checkpoint as ckpt

th.set_num_threads(1)

SHIPPED_TEAM = Path(__file__).resolve().parents[1] / "checkpoints" / "aen_td3" / "team"
# The manifest's keys, in the order they have always been written (actor_views added last, for issue 25).
MANIFEST_KEYS = [
    "format", "format_version", "agents", "files", "algorithms", "algorithm_names", "partners", "layouts",
    "include_shared", "num_timesteps", "agent_num_timesteps", "episodes", "seed", "env", "versions", "saved_at",
    "actor_views",
]


def _team():
    return make_team(parallel_env(n_agents=3), "AENTD3", seed=1, learning_starts=30, batch_size=16, buffer_size=500,
                     policy_kwargs={"net_arch": [8]})


def test_round_trip_through_the_module(tmp_path):
    team = _team()
    team.learn(60)
    path = team.save(tmp_path / "team", include_replay_buffers=True)
    manifest = ckpt.read_manifest(path)
    assert list(manifest) == MANIFEST_KEYS
    assert manifest["format"] == ckpt.MANIFEST_FORMAT and manifest["format_version"] == ckpt.MANIFEST_VERSION
    assert manifest["partners"]["agent_1"] == ["agent_0", "agent_2"]
    assert manifest["algorithms"]["agent_0"] == ckpt.qualname(type(team.models["agent_0"]))
    assert manifest["num_timesteps"] == 60 and manifest["seed"] == 1
    assert manifest["actor_views"] == {a: "own" for a in team.agents}

    manifest2, env, models = ckpt.load_team(path)  # env rebuilt from the recorded factory and kwargs
    assert manifest2 == manifest and isinstance(env, CooperativeLiftEnv) and env.init_kwargs["n_agents"] == 3
    assert list(models) == team.agents
    for agent, model in models.items():
        for k, v in team.models[agent].policy.state_dict().items():
            assert th.equal(model.policy.state_dict()[k], v), (agent, k)
        np.testing.assert_array_equal(model.replay_buffer.observations, team.models[agent].replay_buffer.observations)

    # the module writes what Coordinator.save writes
    again = ckpt.save_team(
        tmp_path / "direct", team.models, partners=manifest["partners"], layouts=manifest["layouts"],
        include_shared=True, num_timesteps=60, episodes=manifest["episodes"], seed=1, env=team.env,
    )
    direct = json.loads((again / ckpt.MANIFEST).read_text())
    drop = ("saved_at", "versions", "files")
    assert {k: v for k, v in direct.items() if k not in drop} == {k: v for k, v in manifest.items() if k not in drop}
    assert sorted(p.name for p in again.iterdir()) == ["agent_0.zip", "agent_1.zip", "agent_2.zip", "manifest.json"]


def test_read_manifest_refuses_what_it_cannot_read(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"manifest\.json is missing"):
        ckpt.read_manifest(tmp_path)
    (tmp_path / ckpt.MANIFEST).write_text(json.dumps({"format": "something.else"}))
    with pytest.raises(ValueError, match=r"not a sb3_aen\.team manifest"):
        ckpt.read_manifest(tmp_path)
    (tmp_path / ckpt.MANIFEST).write_text(json.dumps({"format": ckpt.MANIFEST_FORMAT, "format_version": 99}))
    with pytest.raises(ValueError, match="newer than this sb3_aen reads"):
        ckpt.read_manifest(tmp_path)
    (tmp_path / ckpt.MANIFEST).write_text(json.dumps({"format": ckpt.MANIFEST_FORMAT, "format_version": 1, "env": {}}))
    with pytest.raises(ValueError, match="pass env="):
        ckpt.load_team(tmp_path)


def test_names_and_env_record():
    assert ckpt.import_qualname(ckpt.qualname(Coordinator)) is Coordinator
    assert ckpt.import_qualname("sb3_aen.multiagent.team_checkpoint:load_team") is ckpt.load_team
    assert ckpt.safe_filename("arm/left 1") == "arm_left_1" and ckpt.safe_filename("") == "agent"
    record = ckpt.env_record(parallel_env(n_agents=2))
    assert record["factory"] == "sb3_aen.envs.cooperative:parallel_env" and record["kwargs"]["n_agents"] == 2
    assert {"python", "stable_baselines3", "torch", "numpy"} <= set(ckpt.versions())


def test_the_shipped_team_checkpoint_still_loads():
    pytest.importorskip("mujoco")
    if not (SHIPPED_TEAM / ckpt.MANIFEST).is_file():
        pytest.skip(f"{SHIPPED_TEAM} is not in this checkout")
    team = Coordinator.load(SHIPPED_TEAM, device="cpu", load_replay_buffers=False)
    assert team.agents == ["left", "right"] and team.num_timesteps == ckpt.read_manifest(SHIPPED_TEAM)["num_timesteps"]
    assert team.uses_shared_features
    obs, _ = team.env.reset(seed=0)
    actions = team.predict(obs)
    assert all(a.shape == (3,) and np.all(np.abs(a) <= 0.04 + 1e-7) for a in actions.values())
    team.env.close()

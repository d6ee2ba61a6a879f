"""Demonstrations (issue 37 item 1): a Minari dataset of team episodes that pre-fills every learner's buffer.

What must hold: a dataset round-trips through Minari unchanged; pre-filling stores exactly what the team's
own loop stores for the same episodes (so the scripted warm-up is one producer of demonstrations: a recording of
the scripted lift pre-fills the buffers the online ``warmup_policy: scripted`` fills); a dataset of other agents,
spaces or shared features is refused in one line; the CLI (`record`, `train --demos`) and the zoo take them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sb3_aen.envs.cooperative import parallel_env as cooperative_env
from sb3_aen.multiagent import make_team
from sb3_aen.multiagent.demonstrations import (
    DemonstrationMismatch,
    DemonstrationRecorder,
    Demonstrations,
    add_to_model,
    load_demonstrations,
    record_demonstrations,
)
from tests.two_arm_lift_fixtures import *  # noqa: F403 - MUJOCO_GL / NUMBA_CACHE_DIR for the lift

BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def lift_env(**kwargs):
    from sb3_aen.envs.two_arm_lift import parallel_env

    settings = dict(shared_features="height,tilt,gap", physics="fast", init_noise=1.0)
    return parallel_env(**{**settings, **kwargs})


def push_policy(level: float = 0.7):
    """A plain cooperative-env controller: every agent pushes its bar end up at ``level``."""
    return lambda obs: {a: np.array([level], dtype=np.float32) for a in obs}


def assert_same_rows(model_a, model_b, rows: int, partner: bool = True, atol: float = 1e-6) -> None:
    a, b = model_a.replay_buffer, model_b.replay_buffer
    assert a.pos >= rows and b.pos >= rows
    for name in ("dones", "timeouts"):  # the episode bookkeeping: exact
        np.testing.assert_array_equal(getattr(a, name)[:rows], getattr(b, name)[:rows], err_msg=name)
    for name in BUFFER_FIELDS + (("partner_actions",) if partner else ()):
        x, y = getattr(a, name)[:rows], getattr(b, name)[:rows]
        # actions: scale(unscale(a)) and the AEN's batched estimate differ from the loop's by float rounding only
        np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)


@pytest.fixture(scope="module")
def coop_demos(tmp_path_factory) -> tuple[Demonstrations, Path]:
    demos = record_demonstrations(cooperative_env(shared_features=True), push_policy(), 4, seed=3, noise_std=0.2,
                                  meta={"env": "cooperative", "producer": "push 0.7"})
    return demos, demos.save(tmp_path_factory.mktemp("demos") / "coop")


def test_a_dataset_round_trips_through_minari_unchanged(coop_demos) -> None:
    demos, path = coop_demos
    import minari

    again = load_demonstrations(path)
    assert len(again.episodes) == 4 and again.n_transitions == demos.n_transitions > 0
    assert again.meta["producer"] == "push 0.7" and again.episodes[0].seed == 3
    assert again.view.agents == demos.view.agents and again.view.shared_space == demos.view.shared_space
    for ep, back in zip(demos.episodes, again.episodes):
        for agent in demos.view.agents:
            for name in ("observations", "actions", "rewards", "terminations", "truncations"):
                np.testing.assert_array_equal(getattr(ep, name)[agent], getattr(back, name)[agent], err_msg=name)
        np.testing.assert_array_equal(ep.shared, back.shared)
    # plain Minari reads it too: the Farama format, not a private one
    dataset = minari.MinariDataset(path / "data")
    assert dataset.total_episodes == 4 and set(dataset.action_space.spaces) == set(demos.view.agents)
    assert load_demonstrations(path, episodes=1).n_transitions == len(demos.episodes[0])


def test_save_replaces_only_a_dataset_it_wrote(coop_demos, tmp_path) -> None:
    demos, path = coop_demos
    with pytest.raises(FileExistsError, match="exists"):
        demos.save(path)
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a dataset sb3-aen wrote"):
        demos.save(foreign, overwrite=True)
    assert (foreign / "notes.txt").read_text() == "keep me"
    copy = demos.head(2).save(tmp_path / "copy")
    demos.save(copy, overwrite=True)
    assert len(load_demonstrations(copy).episodes) == 4
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


@pytest.mark.parametrize("algo", ["AENTD3", "ITD3", "TD3"])
def test_prefill_stores_what_the_team_loop_stores(algo) -> None:
    """Record a team's own warm-up, pre-fill a fresh copy of the team: the buffers are the same row for row."""

    def team():
        return make_team(cooperative_env(shared_features=True), algo, seed=5, learning_starts=150, buffer_size=1000,
                         **({"warmup_action_std": 0.3} if algo != "TD3" else {}))

    online, recorder = team(), DemonstrationRecorder()
    online.learn(150, callback=recorder)
    demos = recorder.demonstrations
    assert demos.n_transitions == 150 and len(demos.episodes) > 1  # several episode ends, one unfinished
    prefilled = team()
    assert prefilled.add_demonstrations(demos) == 150
    for agent in online.agents:
        assert_same_rows(online.models[agent], prefilled.models[agent], 150, partner=algo != "TD3")
        if algo == "ITD3":
            assert not prefilled.models[agent].replay_buffer.partner_actions[:150].any()
    assert prefilled.num_timesteps == 0  # learning_starts still counts env steps


def test_a_recording_of_the_scripted_lift_fills_the_buffers_the_scripted_warmup_fills() -> None:
    """The scripted warm-up is one producer: `sb3-aen record --policy scripted`'s episodes, pre-filled, are what
    `warmup_policy: scripted` stores online (the warm-up's N(0, std) off, so both act the script exactly)."""
    from sb3_aen.envs.two_arm_lift import ScriptedLift
    from sb3_aen.workflows.recipe import attach_scripted_warmup, scene_and_start

    steps, seed = 260, 4  # one whole episode (200 steps) and part of the next one
    kwargs = dict(seed=seed, learning_starts=steps, buffer_size=1000, warmup_action_std=None, actor_view="local")
    env = lift_env()
    online = make_team(env, "AENTD3", **kwargs)
    attach_scripted_warmup(online.models, *scene_and_start(env))
    online.learn(steps)
    rec_env = lift_env()
    demos = record_demonstrations(rec_env, ScriptedLift(rec_env.model), 2, seed=seed)
    prefilled = make_team(lift_env(), "AENTD3", **kwargs)
    prefilled.add_demonstrations(demos)
    for agent in online.agents:
        # The online warm-up sends unscale(scale(a)), one float32 rounding away from the script's a, and the IK
        # script feeds that back: measured up to 4e-5 apart after 260 steps. One row out of step would be
        # ~4e-4 rad in the joint angles (0.04 rad/s x 10 ms) and more in the actions.
        assert_same_rows(online.models[agent], prefilled.models[agent], steps, atol=1e-4)
    assert max(ep.rewards["left"].sum() for ep in demos.episodes) > 100  # the script lifts: real demonstrations


def test_a_dataset_of_other_agents_or_spaces_is_refused_in_one_line(coop_demos, tmp_path) -> None:
    demos, path = coop_demos
    lift = make_team(lift_env(), "AENTD3", seed=0, learning_starts=10)
    with pytest.raises(DemonstrationMismatch, match=r"agents \['agent_0', 'agent_1'\] are not the env's \['left', 'right'\]"):
        lift.add_demonstrations(path)
    three = make_team(cooperative_env(n_agents=3, shared_features=True), "AENTD3", seed=0)
    with pytest.raises(DemonstrationMismatch, match="agents"):
        three.add_demonstrations(demos)
    lift_demos = record_demonstrations(lift_env(), lambda obs: {a: np.zeros(3, np.float32) for a in obs}, 1,
                                       max_steps=5, meta={"env": "two_arm_lift"})
    fewer = make_team(lift_env(shared_features="height,tilt"), "AENTD3", seed=0)
    with pytest.raises(DemonstrationMismatch, match=r"shared features has shape \(3,\), the env's \(2,\) "
                                                    r"\(the env's: height, tilt\)") as info:
        fewer.add_demonstrations(lift_demos)
    assert "\n" not in str(info.value)
    no_shared = make_team(cooperative_env(shared_features=False), "AENTD3", seed=0, learning_starts=10)
    no_shared.add_demonstrations(demos)  # the dataset has more than the views need: fine
    tiny = make_team(cooperative_env(shared_features=True), "AENTD3", seed=0, buffer_size=10)
    with pytest.raises(ValueError, match="do not fit the replay buffer"):
        tiny.add_demonstrations(demos)
    with pytest.raises(FileNotFoundError, match="no demonstrations at"):
        load_demonstrations(tmp_path / "missing")


def test_a_centralized_model_is_prefilled_on_the_joint_view(coop_demos) -> None:
    from stable_baselines3 import TD3

    from sb3_aen.multiagent.views import CentralizedEnv

    demos, _ = coop_demos
    env = cooperative_env(shared_features=True)
    model = TD3("MlpPolicy", CentralizedEnv(env), learning_starts=10, buffer_size=500, seed=0)
    assert add_to_model(model, env, demos) == demos.n_transitions
    first = demos.episodes[0]
    joint = np.concatenate([first.observations["agent_0"][0], first.observations["agent_1"][0], first.shared[0]])
    np.testing.assert_array_equal(model.replay_buffer.observations[0, 0], joint)
    np.testing.assert_allclose(model.replay_buffer.rewards[: len(first), 0],
                               np.mean([first.rewards[a] for a in demos.view.agents], axis=0), atol=1e-6)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    return subprocess.run([sys.executable, "-m", "sb3_aen.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def test_record_then_train_with_demos_from_the_command_line(tmp_path) -> None:
    rec = _cli("record", "lift", "--policy", "scripted", "--episodes", "1", "--noise-std", "0.1",
               "--no-progress-bar", cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    assert "1 episodes, 200 transitions per agent" in rec.stdout
    demos = load_demonstrations(tmp_path / "lift")
    assert demos.meta["env_kwargs"]["physics"] == "fast" and demos.meta["noise_std"] == 0.1
    train = _cli("train", "--algo", "aen_td3", "--demos", "lift", "--timesteps", "60", "--eval-freq", "0",
                 "--set", "learning_starts=30", "--out", "run", "--no-progress-bar", cwd=tmp_path)
    assert train.returncode == 0, train.stderr
    assert "200 rows pre-filled per replay buffer" in train.stdout
    config = json.loads((tmp_path / "run" / "config.json").read_text())["hyperparams"]
    assert config["demos"] == str(tmp_path / "lift") and config["warmup_policy"] == "none"
    # a team trained on other shared features refuses the dataset before any folder is written
    bad = _cli("train", "--algo", "aen_td3", "--demos", "lift", "--timesteps", "60", "--out", "bad",
               "--set", "env_kwargs.shared_features=height,tilt", cwd=tmp_path)
    assert bad.returncode == 2 and "shared features has shape (3,), the env's (2,)" in bad.stderr
    assert not (tmp_path / "bad").exists()
    again = _cli("record", "lift", "--policy", "scripted", "--episodes", "1", cwd=tmp_path)
    assert again.returncode == 2 and "exists" in again.stderr
    assert _cli("train", "--resume", "run", "--demos", "lift", cwd=tmp_path).returncode == 2


def test_the_zoo_prefills_a_team_from_demos(coop_demos, tmp_path) -> None:
    _, path = coop_demos
    out = subprocess.run(
        [sys.executable, "-m", "sb3_aen.zoo", "train", "--algo", "aen_td3", "--env", "sb3_aen/CooperativeLift-v0",
         "-n", "120", "-f", str(tmp_path / "logs"), "-params", f"demos:'{path}'", "learning_starts:50"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"{load_demonstrations(path).n_transitions} rows pre-filled per replay buffer" in out.stdout

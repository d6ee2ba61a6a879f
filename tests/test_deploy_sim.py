"""The controller on real physics: the two-arm lift simulator driven at 20 Hz through interpolation and safety."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("mujoco")

from sb3_aen.deploy.cli import main as cli_main
from sb3_aen.deploy.controller import ScriptedLiftPolicy, replay_in_sim
from sb3_aen.deploy.safety import SafetyLimits


def test_scripted_lift_at_20hz_through_the_controller_lifts_the_pot():
    run = replay_in_sim("scripted", control_rate_hz=20.0, interpolate=True)
    assert run.report.ticks == 1000 and run.report.policy_calls == 200  # 200 policy steps, 5 ticks each
    assert run.success and run.final_pot_height > 1.3
    assert not run.env_safety_stop and not run.report.safe_stopped
    assert run.report.safety_counts.get("delta_refused", 0) == 0
    # The env measured the gripper distance every tick and it stayed inside the 2 cm margin.
    assert np.nanmax(run.log.column("gripper_dist_dev")) < 0.02
    assert run.smoothness["max_step"] <= 0.02


def test_enforced_change_limit_refuses_the_unsmoothed_4hz_profile():
    """The paper's reason for interpolating: held 4 Hz steps trip the acceleration filter, interpolated ones do not."""
    run = replay_in_sim("scripted", interpolate=False, limits=SafetyLimits(max_delta=0.02, delta_mode="hold"),
                        policy_steps=10)
    assert run.report.safe_stopped and run.report.end_reason == "safety_refusal_streak"
    assert run.report.safety_counts["delta_refused"] > 0 and not run.success


@pytest.mark.slow
def test_cli_sim_replay_with_comparison(tmp_path):
    assert cli_main(["deploy", "--sim", "--scripted", "--compare", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    interp, hold = summary["runs"]
    assert interp["success"] and hold["success"]
    assert interp["max_cmd_step"] < hold["max_cmd_step"] / 3  # the smoother command profile
    assert interp["delta_exceeded"] == 0 < hold["delta_exceeded"]
    assert (tmp_path / "command_profile.png").stat().st_size > 20_000
    assert (tmp_path / "run0_interp.csv").is_file() and (tmp_path / "run1_hold.csv").is_file()


class _View(gym.Env):
    """Spaces of one arm's AEN-TD3 view (own 6 joints + partner 6 joints -> 3 velocities); never stepped."""

    observation_space = gym.spaces.Box(-6.3, 6.3, shape=(12,), dtype=np.float32)
    action_space = gym.spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(12, np.float32), {}

    def step(self, action):
        return np.zeros(12, np.float32), 0.0, False, True, {}


@pytest.mark.slow
def test_exported_aentd3_team_lifts_the_pot_at_20hz(tmp_path):
    """End to end: AEN-TD3 zips -> ONNX export -> torch-free controller -> physics.

    Training a lifting team takes hours, so the two actors are distilled from the scripted lift
    (behaviour cloning on the states the lift visits); what is under test is everything after the
    weights: zip, export, manifest fields, team assembly, interpolation, safety, simulator.
    """
    th = pytest.importorskip("torch")
    from sb3_aen import AENTD3
    from sb3_aen.common.layout import ObservationLayout
    from sb3_aen.export import export_team

    th.manual_seed(0)
    # States and scripted actions from a 20 Hz controller replay (the policy is sampled at 4 Hz).
    from sb3_aen.envs.two_arm_lift import parallel_env

    pairs = []
    scripted = ScriptedLiftPolicy(parallel_env(backend="mujoco").model)

    def recording(signals):
        a = scripted(signals)
        pairs.append((np.asarray(signals["left.q"]), a[:3]))
        pairs.append((np.asarray(signals["right.q"]), a[3:]))
        return a

    assert replay_in_sim(recording, policy_rate_hz=4.0).success
    X = th.tensor(np.array([q for q, _ in pairs]), dtype=th.float32)
    Y = th.tensor(np.array([a for _, a in pairs]), dtype=th.float32) / 0.04

    zips = {}
    for agent in ("left", "right"):
        model = AENTD3("MlpPolicy", _View(), observation_layout=ObservationLayout.consecutive(6, [6]),
                       partner_action_space=gym.spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32),
                       policy_kwargs=dict(net_arch=[64, 64]), seed=0, device="cpu")
        actor = model.policy.actor
        opt = th.optim.Adam(actor.parameters(), lr=3e-3)
        for _ in range(1500):
            loss = ((actor(th.cat([X, X], 1)) - Y) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        zips[agent] = tmp_path / f"{agent}.zip"
        model.save(zips[agent])

    out = export_team(zips, tmp_path / "export", fields="two_arm_lift")
    run = replay_in_sim(out)
    assert run.success and run.final_pot_height > 1.3, run.row()
    assert not run.env_safety_stop and not run.report.safe_stopped
    assert run.report.safety_counts.get("delta_refused", 0) == 0

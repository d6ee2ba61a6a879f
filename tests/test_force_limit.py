"""Issue 27, the env: ``force_limit=`` ends an episode (``force_stop``) when a gripper's handle force exceeds it."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env
from sb3_aen.envs.two_arm_lift.task import TwoArmLiftConfig, evaluate_step
from sb3_aen.workflows.evaluation import format_table, summarize
from sb3_aen.workflows.episode_metrics import EpisodeMetrics

SQUEEZE = np.array([0.0, 0.03, -0.03])  # elbow in, wrist back: both grippers push toward the pot (~42 N in 6 steps)


def _squeeze(env, steps: int = 8):  # type: ignore[no-untyped-def]
    env.reset()
    infos_seen = []
    for _ in range(steps):
        _, _, terms, truncs, infos = env.step({a: SQUEEZE for a in ("left", "right")})
        infos_seen.append(infos["left"])
        if terms["left"] or truncs["left"]:
            return infos_seen, terms["left"]
    return infos_seen, False


def test_squeezing_past_the_limit_ends_the_episode_on_that_step():
    free, _ = _squeeze(parallel_env(delta=1.0))  # no limit: how the force rises
    forces = [i["handle_force_max"] for i in free]
    assert max(forces) > 30.0 and all(not i["force_stop"] for i in free)
    first_over = next(k for k, f in enumerate(forces) if f > 30.0)

    limited, terminated = _squeeze(parallel_env(delta=1.0, force_limit=30.0))
    assert terminated and len(limited) == first_over + 1  # the step that exceeds it ends the episode, no later
    last = limited[-1]
    assert last["force_stop"] and not last["safety_stop"] and last["is_success"] is False
    assert all(i["handle_force_max"] <= 30.0 and not i["force_stop"] for i in limited[:-1])
    # same physics until then: the limit only reads the force
    assert np.allclose([i["handle_force_max"] for i in limited], forces[: first_over + 1])


def test_the_scripted_lift_keeps_well_under_a_30_newton_limit():
    env = parallel_env(force_limit=30.0)
    obs, _ = env.reset()
    ctl = ScriptedLift(env.model)
    peak, infos = 0.0, {}
    for _ in range(200):
        obs, _, terms, truncs, infos = env.step(ctl(obs))
        peak = max(peak, infos["left"]["handle_force_max"])
        if terms["left"] or truncs["left"]:
            break
    assert not infos["left"]["force_stop"] and infos["left"]["is_success"], peak
    assert peak < 30.0


def test_force_limit_is_live_and_validated():
    env = parallel_env()
    assert env.force_limit is None
    env.force_limit = 25
    assert env.force_limit == env.config.force_limit == 25.0
    env.set_force_limit(None)
    assert env.force_limit is None
    for bad in (0, -1.0, float("nan"), float("inf"), "30", True):
        with pytest.raises(ValueError, match="force_limit"):
            env.set_force_limit(bad)
        with pytest.raises(ValueError, match="force_limit"):
            parallel_env(force_limit=bad)


def test_evaluate_step_force_stop_rules():
    cfg = TwoArmLiftConfig(force_limit=20.0, termination_penalty=5.0, horizon=10)
    kwargs = dict(pot_height=1.0, tilt=0.0, gripper_dist_dev=0.0)
    under = evaluate_step(cfg, step=10, handle_force=20.0, **kwargs)  # at the limit: not over it
    assert not under.force_stop and under.truncated and not under.terminated
    over = evaluate_step(cfg, step=10, handle_force=20.5, **kwargs)
    assert over.force_stop and over.terminated and not over.truncated and over.is_success is False
    assert over.reward == pytest.approx(under.reward - 5.0)  # the termination penalty applies to it too
    assert evaluate_step(cfg, step=3, handle_force=float("nan"), **kwargs).force_stop  # an unreadable force stops
    free = evaluate_step(TwoArmLiftConfig(), step=3, handle_force=1e6, **kwargs)
    assert not free.force_stop and not free.terminated  # None: the paper's task


def test_force_stops_reach_the_logs_and_the_evaluation_table():
    metrics = EpisodeMetrics()
    metrics.step(1.0, {"pot_height": 1.0, "handle_force_max": 31.0, "force_stop": True, "safety_stop": False})
    end = {"pot_height": 1.0, "force_stop": True, "safety_stop": False, "is_success": False}
    assert metrics.row(end, terminated=True)["force_stop"] is True
    record = metrics.record(end, terminated=True)
    assert record["force_stop"] is True
    summary = summarize([record, {**record, "force_stop": False}])
    assert summary["force_stops"] == 1 and summary["force_stop"] == 0.5
    table = format_table([{**summary, "run": "r", "backend": "mujoco"}])
    assert "force stops" in table and "1/2" in table

"""benchmarks/probe_pot_drop.py: its scripted probes and contact reading on the real (MuJoCo) lift."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_aen.envs.two_arm_lift import parallel_env
from tests.benchmark_modules import load_benchmark


@pytest.fixture(scope="module")
def probe():
    return load_benchmark("probe_pot_drop")


def test_scripted_probes_and_contacts(probe):
    env = parallel_env()
    env.reset()
    env.step({agent: np.zeros(3) for agent in env.agents})  # contacts are computed by a physics step
    assert probe.gripper_contacts(env) == {0, 1}  # the grasped start: both grippers on their handles
    level = probe.scripted_episode(env)
    assert level["steps"] == 200 and level["final_height"] > 1.3 and not level["safety_stop"]
    tilted = probe.scripted_episode(env, right_lag=0.08)  # one arm 8 cm lower: tilted, still held
    assert tilted["max_tilt"] > 0.2 and tilted["final_height"] > 1.3
    assert probe.gripper_contacts(env) == {0, 1}
    env.close()


def test_replay_starts_logs_contacts(probe, tmp_path):
    """The --starts replay on the shipped team: per-step columns and the episode summary, 4 control steps."""
    from pathlib import Path

    run = Path(__file__).resolve().parents[1] / "checkpoints" / "aen_td3"
    episodes = probe.replay_starts(str(run), [0, 3], physics="fast", env_overrides={"horizon": 4})
    assert [ep["summary"]["start"] for ep in episodes] == [0, 3]
    for ep in episodes:
        rows, summary = ep["rows"], ep["summary"]
        assert len(rows) == 4 and [r["step"] for r in rows] == [1, 2, 3, 4]
        assert set(probe.TRACE_COLUMNS) <= set(rows[0])
        assert all(r["force_left_N"] > 10 and r["force_right_N"] > 10 for r in rows)  # the grasped start holds
        assert all(r["axis_tilt_left_deg"] < 30 and abs(r["gripper_dist_dev_mm"]) < 20 for r in rows)
        assert summary["outcome"] == "not lifted" and summary["steps"] == 4  # 4 steps cannot reach 1.3 m
        assert summary["lost_step"] is None and summary["lost_by"] is None
        assert summary["final_contact"] == (True, True) and summary["before"]["step"] == 4
        assert summary["force_step1"][0] > 10 and summary["max_height"] >= summary["final_height"] > 0.8
    lines = probe.starts_table(episodes, {})
    assert len(lines) == 2 + 2 + 3 + 2 and "| aen_td3 | fast | 3 | not lifted (4) |" in lines[3]
    trace = tmp_path / "trace.csv"
    probe.write_trace_csv(str(trace), episodes)
    text = trace.read_text().splitlines()
    assert text[0].split(",") == list(probe.TRACE_COLUMNS) and len(text) == 1 + 8
    assert probe.parse_starts("0,3-5") == [0, 3, 4, 5]


def test_summarize_episode_finds_the_first_lost_contact(probe):
    base = {k: 0.0 for k in probe.TRACE_COLUMNS}
    rows = []
    for step, (height, left, right) in enumerate([(1.0, 20, 20), (1.35, 20, 6), (1.35, 0, 5), (0.9, 0, 0)], 1):
        rows.append({**base, "step": step, "pot_height": height, "force_left_N": float(left),
                     "force_right_N": float(right), "gripper_dist_dev_mm": -3.0 * step})
    s = probe.summarize_episode(rows, {"is_success": False, "safety_stop": False}, terminated=False)
    assert s["outcome"] == "drop (no safety stop)" and s["lost_step"] == 3 and s["lost_by"] == "left"
    assert s["lost_right"] == 4 and s["before"]["step"] == 2 and s["before"]["force_right_N"] == 6.0
    assert s["max_abs_dev_mm"] == -12.0 and s["max_abs_dev_step"] == 4 and s["final_contact"] == (False, False)
    stopped = probe.summarize_episode(rows[:2], {"safety_stop": True}, terminated=True)
    assert stopped["outcome"] == "safety stop" and stopped["lost_step"] is None

"""benchmarks/probe_robustness.py: its policy wrappers (joint-reading noise, action delay) and the script end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.benchmark_modules import load_benchmark

ROOT = Path(__file__).resolve().parents[1]
AEN_TD3 = ROOT / "checkpoints" / "aen_td3"


@pytest.fixture(scope="module")
def probe():
    return load_benchmark("probe_robustness")


class RecordingTeam:
    """A Coordinator stand-in: records what it is shown, acts with a counter."""

    models = {"left": None, "right": None}
    uses_shared_features = True

    def __init__(self) -> None:
        self.seen: list = []
        self.shared: list = []
        self.calls = 0

    def predict(self, joint_obs, deterministic=True, shared_obs=None):
        self.seen.append({a: np.array(o) for a, o in joint_obs.items()})
        self.shared.append(shared_obs)
        self.calls += 1
        return {a: np.full(3, 0.01 * self.calls, dtype=np.float32) for a in joint_obs}


class RecordingModel:
    """An SB3 model stand-in on the centralized env (12 joint angles + 3 shared features)."""

    def __init__(self) -> None:
        self.seen: list = []
        self.calls = 0

    def predict(self, obs, deterministic=True):
        self.seen.append(np.array(obs))
        self.calls += 1
        return np.full(6, 0.01 * self.calls, dtype=np.float32), None


def _team_obs():
    return {"left": np.linspace(-1, 1, 6, dtype=np.float32), "right": np.linspace(1, -1, 6, dtype=np.float32)}


def test_joint_noise_perturbs_the_joint_angles_by_sigma_and_is_reproducible(probe):
    sigma, obs = 0.005, _team_obs()
    shared = np.array([0.87, 0.01, 0.1], dtype=np.float32)
    team = RecordingTeam()
    noisy = probe.JointNoise(team, sigma, seed=3)
    assert noisy.models is team.models and noisy.uses_shared_features  # still looks like a team to rollout_team
    noisy.reset(0)
    for _ in range(400):
        noisy.predict(obs, shared_obs=shared)
    diffs = np.array([[s[a] - obs[a] for a in ("left", "right")] for s in team.seen])  # (400, 2, 6)
    assert diffs.std() == pytest.approx(sigma, rel=0.1) and abs(diffs.mean()) < 3 * sigma / np.sqrt(diffs.size)
    assert np.all(np.abs(diffs) > 0)  # every joint of both arms
    assert all(s is shared for s in team.shared)  # shared features passed on untouched
    np.testing.assert_array_equal(obs["left"], np.linspace(-1, 1, 6, dtype=np.float32))  # caller's obs untouched

    again = RecordingTeam()
    rerun = probe.JointNoise(again, sigma, seed=3)
    rerun.reset(0)
    for _ in range(400):
        rerun.predict(obs, shared_obs=shared)
    for a, b in zip(team.seen, again.seen):
        np.testing.assert_array_equal(a["left"], b["left"])
        np.testing.assert_array_equal(a["right"], b["right"])
    other = RecordingTeam()
    probe.JointNoise(other, sigma, seed=4).predict(obs, shared_obs=shared)
    assert not np.array_equal(other.seen[0]["left"], team.seen[0]["left"])

    # centralized: the 12 joint angles get noise, the shared features after them do not
    model = RecordingModel()
    central = probe.JointNoise(model, sigma, seed=3)
    assert central.kind == "single"
    x = np.concatenate([obs["left"], obs["right"], shared])
    central.reset(1)
    for _ in range(400):
        action, state = central.predict(x)
    assert action.shape == (6,) and state is None
    seen = np.array(model.seen)
    assert (seen[:, :12] - x[:12]).std() == pytest.approx(sigma, rel=0.1)
    np.testing.assert_array_equal(seen[:, 12:], np.broadcast_to(x[12:], (400, 3)))
    first = seen[0].copy()
    central.reset(1)
    central.predict(x)
    np.testing.assert_array_equal(model.seen[-1], first)  # same episode seed, same noise

    with pytest.raises(ValueError, match="sigma"):
        probe.JointNoise(model, -0.1)


def test_action_delay_applies_the_previous_action(probe):
    team = RecordingTeam()
    delayed = probe.ActionDelay(team, 1)
    delayed.reset(0)
    applied = [delayed.predict(_team_obs(), shared_obs=None) for _ in range(4)]
    np.testing.assert_array_equal(applied[0]["left"], np.zeros(3))  # zero at step 0
    for t in range(1, 4):  # step t applies what the policy chose at step t-1 (its t-th call: 0.01 t)
        for agent in ("left", "right"):
            np.testing.assert_allclose(applied[t][agent], np.full(3, 0.01 * t))
    delayed.reset(1)  # a new episode starts from zero again
    np.testing.assert_array_equal(delayed.predict(_team_obs())["right"], np.zeros(3))

    model = RecordingModel()
    central = probe.ActionDelay(model, 1)
    central.reset(0)
    actions = [central.predict(np.zeros(15, dtype=np.float32))[0] for _ in range(3)]
    np.testing.assert_array_equal(actions[0], np.zeros(6))
    np.testing.assert_allclose(actions[1], np.full(6, 0.01))
    np.testing.assert_allclose(actions[2], np.full(6, 0.02))


def test_script_end_to_end_on_the_shipped_team(probe, tmp_path, capsys):
    out = tmp_path / "robustness.md"
    rc = probe.main([str(AEN_TD3), "--horizon", "5", "--starts", "1", "--conditions", "noise0.01", "delay1",
                     "mass1.3", "--out", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "--horizon 5 --starts 1" in text and "python benchmarks/probe_robustness.py" in text
    table = [line for line in text.splitlines() if line.startswith("| ")]
    assert table[0].startswith("| condition | success | final pot height (m) | max tilt (deg) | safety stop |")
    rows = {line.split(" | ")[0][2:]: line for line in table[1:]}
    assert set(rows) == {"joint-reading noise sigma=0.01 rad", "action delay 1 step", "pot mass x1.3"}
    for line in rows.values():  # 5 steps do not lift the pot: no success, still held, no safety stop
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1] == "no" and 0.85 < float(cells[2]) < 0.9 and cells[4] == "no" and cells[5] == "0/1"
    assert "pot mass x1.3" in capsys.readouterr().out


def test_clear_errors(probe, tmp_path, capsys):
    assert probe.main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "does not exist" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit):
        probe.main([str(AEN_TD3), "--starts", "-1"])
    with pytest.raises(SystemExit):
        probe.main([str(AEN_TD3), "--conditions", "wind"])
    assert probe.main([str(AEN_TD3), "--backend", "robosuite", "--starts", "2"]) == 2
    assert "mujoco backend" in capsys.readouterr().err

"""Physics / grip settings, perturbed starts, domain randomization and the divergence detector of the lift."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium import spaces

from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env
from sb3_aen.envs.two_arm_lift.physics import GRIPS, PHYSICS, gripper_dofs
from tests import two_arm_lift_fixtures as fixtures
from tests.two_arm_lift_fixtures import run_episode

mujoco_env = fixtures.mujoco_env  # the session fixture shared by the lift test modules
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fast_noisy_env():
    env = parallel_env(physics="fast", init_noise=1.0)
    yield env
    env.close()


# -- bad input -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"physics": "coarse"}, "unknown physics 'coarse'"),
        ({"grip": "glue"}, "unknown grip 'glue'"),
        ({"init_noise": -0.1}, "init_noise must be a finite number >= 0"),
        ({"init_noise": float("nan")}, "init_noise must be a finite number >= 0"),
        ({"init_noise": True}, "init_noise must be a number"),
        ({"init_noise": "1"}, "init_noise must be a number"),
        ({"randomize": {"mass": (1.2, 0.8)}}, "empty range"),
        ({"randomize": {"mass": (0.0, 1.0)}}, "not physical"),
        ({"randomize": {"friction": (-1.0, 1.0)}}, "not physical"),
        ({"randomize": {"mass": (0.8, float("inf"))}}, "must be finite"),
        ({"randomize": {"colour": (0.8, 1.2)}}, "unknown key 'colour'"),
        ({"randomize": {"mass": 1.2}}, "pair of scales"),
        ({"randomize": {"mass": "12"}}, "pair of scales"),  # issue 28: read as (1, 2) before
        ({"randomize": {"mass": (True, True)}}, "pair of scales"),  # issue 28: accepted as (1, 1) before
        ({"randomize": "heavy"}, "randomize must be a dict"),
        ({"backend": "robosuite", "physics": "fast"}, "robosuite backend runs physics='reference' only"),
        ({"backend": "robosuite", "init_noise": 0.5}, "need backend='mujoco'"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        parallel_env(**kwargs)


# -- settings reach the model ---------------------------------------------------------------------------------
def test_physics_and_grip_are_applied_to_separate_models(mujoco_env):
    fast = parallel_env(physics="fast", grip="holding")
    ref, m = mujoco_env.backend, fast.backend.model
    assert (ref.model.opt.timestep, ref.n_substeps, ref.model.opt.integrator) == (0.002, 125, mujoco.mjtIntegrator.mjINT_EULER)
    assert ref.model.opt.noslip_iterations == 0
    assert (m.opt.timestep, fast.backend.n_substeps, m.opt.integrator) == (0.01, 25, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    assert m.opt.noslip_iterations == GRIPS["holding"].noslip_iterations
    dofs = gripper_dofs(m)
    assert len(dofs) == 12
    np.testing.assert_allclose(m.dof_armature[dofs] - ref.model.dof_armature[dofs], PHYSICS["fast"].gripper_armature)
    # the controller is the reference's on every physics: same actuator gains
    np.testing.assert_array_equal(m.actuator_gainprm, ref.model.actuator_gainprm)


@pytest.mark.parametrize("physics", ["reference", "fast"])
@pytest.mark.parametrize("grip", ["reference", "holding"])
def test_scripted_lift_succeeds_on_every_physics_and_grip(physics, grip):
    env = parallel_env(physics=physics, grip=grip)
    trace = run_episode(env, ScriptedLift(env.model))
    last = trace.infos[-1]
    assert last["is_success"] and not last["safety_stop"] and not last["sim_unstable"], last
    assert last["pot_height"] > 1.35


# -- perturbed starts ----------------------------------------------------------------------------------------
def test_reset_seed_picks_the_start(fast_noisy_env):
    env = fast_noisy_env
    _, info_a = env.reset(seed=3)
    q_a = env.backend.data.qpos.copy()
    _, info_b = env.reset(seed=3)
    np.testing.assert_array_equal(env.backend.data.qpos, q_a)
    assert info_a["left"]["start_index"] == info_b["left"]["start_index"] == 3
    starts = set()
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        assert info["left"]["gripper_dist_dev"] == 0.0  # d_0 is this episode's own start distance
        starts.add(tuple(np.round(np.concatenate([obs["left"], obs["right"]]), 6)))
    assert len(starts) == 5
    # unseeded resets continue a sequence fixed by the last seed
    env.reset(seed=11)
    seq1 = [env.reset()[1]["left"]["start_index"] for _ in range(4)]
    env.reset(seed=11)
    seq2 = [env.reset()[1]["left"]["start_index"] for _ in range(4)]
    assert seq1 == seq2 and len(set(seq1)) > 1


def test_start_ranges_and_nominal_without_noise(fast_noisy_env, mujoco_env):
    from sb3_aen.envs.two_arm_lift.starts import POT_SHIFT, POT_YAW

    env = fast_noisy_env
    pot = env.backend.index.pot_body
    shifts, yaws = [], []
    for seed in range(20):
        env.reset(seed=seed)
        shifts.append(env.backend.data.xpos[pot, :2].copy())
        quat = env.backend.data.xquat[pot]
        yaws.append(2 * np.arctan2(quat[3], quat[0]))
    shifts = np.array(shifts)
    assert np.all(np.abs(shifts) <= POT_SHIFT + 0.003) and shifts.std() > 0.005
    yaw = np.unwrap(np.array(yaws))
    assert np.ptp(yaw) > 0.05 and np.ptp(yaw) <= 2 * POT_YAW + 0.01
    # init_noise=0: every seed is the nominal start
    mujoco_env.reset(seed=0)
    q0 = mujoco_env.backend.data.qpos.copy()
    mujoco_env.reset(seed=7)
    np.testing.assert_array_equal(mujoco_env.backend.data.qpos, q0)


def test_scripted_lift_on_perturbed_starts(fast_noisy_env):
    env = fast_noisy_env
    lift = ScriptedLift(env.model)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        lift.reset()
        while env.agents:
            obs, _, _, _, infos = env.step(lift(obs))
        assert infos["left"]["is_success"], (seed, infos["left"])


def test_start_bank_is_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_AEN_CACHE_DIR", str(tmp_path))
    env = parallel_env(physics="fast", init_noise=0.5)
    files = list((tmp_path / "starts").glob("*.npz"))
    assert len(files) == 1
    again = parallel_env(physics="fast", init_noise=0.5)  # loaded, not rebuilt: identical states
    for k in (0, 100, 255):
        np.testing.assert_array_equal(env.start_bank[k].qpos, again.start_bank[k].qpos)
    assert not list((tmp_path / "starts").glob(".*tmp*"))
    # issue 28: a damaged, foreign or NaN cache file is rebuilt, never trusted (it used to raise BadZipFile, or load)
    from sb3_aen.envs.two_arm_lift.starts import StartBank

    (path,) = files
    good = path.read_bytes()
    with np.load(path) as f:
        arrays = dict(f)
    nan_bank = {**arrays, "qpos": arrays["qpos"].copy()}
    nan_bank["qpos"][7, 0] = np.nan
    foreign = {**arrays, "key": np.array(env.start_bank.key.replace("|0.5|", "|1.0|"))}  # another init_noise's
    # issue 40: fields of the wrong width (broadcast over the state by SimState.restore: one velocity for every
    # joint), too few rows (an IndexError mid-load), or complex (a NaN dropped with the imaginary part) loaded
    narrow = {**arrays, "qvel": arrays["qvel"][:, :1].copy()}
    short = {**arrays, "time": arrays["time"][:10].copy()}
    complex_nan = {**arrays, "qpos": arrays["qpos"].astype(complex)}
    complex_nan["qpos"][3, 0] += complex(0, np.nan)
    nan_velocity = {**arrays, "qacc_warmstart": arrays["qacc_warmstart"].copy()}
    nan_velocity["qacc_warmstart"][0, 0] = np.inf
    for what, write in (("truncated", lambda: path.write_bytes(good[: len(good) // 2])),
                        ("bit-flipped", lambda: path.write_bytes(good[:300] + bytes([good[300] ^ 0xFF]) + good[301:])),
                        ("NaN", lambda: np.savez(path, **nan_bank)), ("foreign", lambda: np.savez(path, **foreign)),
                        ("narrow qvel", lambda: np.savez(path, **narrow)), ("short", lambda: np.savez(path, **short)),
                        ("complex NaN", lambda: np.savez(path, **complex_nan)),
                        ("inf warm start", lambda: np.savez(path, **nan_velocity))):
        write()
        assert env.start_bank._load(env.backend) is None, what
    key = env.start_bank.key.split("|", 3)[3]
    for damage in (lambda: path.write_bytes(good[: len(good) // 2]), lambda: np.savez(path, **narrow)):
        damage()
        rebuilt = StartBank(env.backend, 0.5, key)  # no exception: rebuilt and re-cached
        for k in (3, 200):
            np.testing.assert_array_equal(rebuilt[k].qpos, env.start_bank[k].qpos)
            np.testing.assert_array_equal(rebuilt[k].qvel, env.start_bank[k].qvel)
        assert env.start_bank._load(env.backend) is not None


def test_a_hopeless_init_noise_is_refused_after_a_few_draws():
    with pytest.raises(ValueError, match=r"init_noise=1e\+06: none of 32 perturbed starts settled"):
        parallel_env(physics="fast", init_noise=1e6)


# -- domain randomization ------------------------------------------------------------------------------------
def test_randomize_scales_the_pot_per_episode_on_its_own_model(mujoco_env):
    env = parallel_env(randomize={"mass": (0.8, 1.2), "friction": (0.7, 0.7)}, seed=0)
    nominal = mujoco_env.backend.model.body_mass[mujoco_env.backend.index.pot_body]
    masses = []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        scale = info["left"]["pot_mass_scale"]
        assert 0.8 <= scale <= 1.2 and info["left"]["pot_friction_scale"] == 0.7
        masses.append(env.backend.model.body_mass[env.backend.index.pot_body])
        np.testing.assert_allclose(masses[-1], nominal * scale)
    assert len(set(np.round(masses, 9))) == 6
    assert mujoco_env.backend.model.body_mass[mujoco_env.backend.index.pot_body] == nominal  # shared model untouched


# -- divergence ------------------------------------------------------------------------------------------------
def test_a_diverged_step_ends_the_episode_flagged(mujoco_env):
    env = mujoco_env
    obs, _ = env.reset()
    zero = {a: np.zeros(3) for a in env.agents}
    obs, _, _, _, infos = env.step(zero)
    assert infos["left"]["sim_unstable"] is False
    env.backend.data.qvel[:] = np.nan  # what a blown-up step leaves: MuJoCo warns (BADQVEL) and resets
    new_obs, rewards, terms, truncs, infos = env.step(zero)
    assert infos["left"]["sim_unstable"] and infos["right"]["sim_unstable"]
    assert truncs["left"] and not terms["left"] and rewards["left"] == 0.0 and not infos["left"]["is_success"]
    np.testing.assert_array_equal(new_obs["left"], obs["left"])  # the last valid observation, not the reset state
    assert env.agents == []
    env.reset()
    assert env.step(zero)[4]["left"]["sim_unstable"] is False


class _UnstableEvery(gym.Env):
    """Episodes of 5 steps; every 3rd episode's 3rd step 'diverges' (info sim_unstable, truncated)."""

    observation_space = spaces.Box(-1, 1, (2,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self):
        self.episode = -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        unstable = self.episode % 3 == 0 and self.t == 3
        obs = np.full(2, 0.1 * self.t, np.float32)
        return obs, 1.0, False, unstable or self.t >= 5, {"sim_unstable": unstable}


def test_learners_drop_diverged_transitions_and_reset_the_warmup_policy():
    from sb3_aen import AENTD3, TD3, ObservationLayout

    class Behaviour:
        resets = 0

        def reset(self):
            self.resets += 1

        def __call__(self, obs):
            return np.zeros((len(obs), 1), np.float32)

    for cls, extra in (
        (TD3, {}),
        (AENTD3, dict(observation_layout=ObservationLayout(own=(0, 1), partners=[(1, 2)]),
                      partner_action_space=spaces.Box(-1, 1, (1,), np.float32))),
    ):
        model = cls("MlpPolicy", _UnstableEvery(), learning_starts=1000, seed=0, **extra)
        model.warmup_policy = behaviour = Behaviour()
        # 30 steps: episodes 0, 3 and 6 end with an unstable 3rd step (3 + 5 + 5 + 3 + 5 + 5 + 3 = 29), episode 7
        # has begun
        model.learn(30)
        assert model.n_unstable_dropped == 3
        assert model.replay_buffer.size() == 27
        stored = model.replay_buffer.next_observations[:27, 0]
        assert not np.any(np.all(np.isclose(stored, 0.3), axis=-1) & (model.replay_buffer.dones[:27, 0] == 1))
        assert behaviour.resets == 8  # one per episode start


# -- logs, evaluation, snapshots --------------------------------------------------------------------------------
def test_csv_log_extends_an_older_header(tmp_path):
    from sb3_aen.workflows.io import CsvLog

    path = tmp_path / "episodes.csv"
    path.write_text("a,b\n1,2\n")
    log = CsvLog(path, ["a", "b", "sim_unstable"])
    log.write({"a": 3, "b": 4, "sim_unstable": True})
    log.close()
    assert path.read_text().splitlines() == ["a,b,sim_unstable", "1,2,", "3,4,1"]
    with pytest.raises(ValueError, match="differs"):
        CsvLog(path, ["b", "a"])


def test_evaluate_judges_on_starts_and_another_physics(tmp_path):
    from sb3_aen.workflows.evaluation import evaluate_run, format_table, run_env_kwargs
    from sb3_aen.workflows.runs import read_run

    run = tmp_path / "aen_td3"
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", run)
    config = json.loads((run / "config.json").read_text())
    config["env_kwargs"] = {**config.get("env_kwargs", {}), "physics": "fast", "init_noise": 1.0,
                            "randomize": {"mass": [0.8, 1.2]}}
    (run / "config.json").write_text(json.dumps(config))
    info = read_run(run)
    _, kwargs = run_env_kwargs(info, "robosuite")
    assert kwargs["physics"] == "reference" and kwargs["init_noise"] == 0.0 and kwargs["randomize"] is None
    _, kwargs = run_env_kwargs(info, physics="reference")
    assert kwargs["physics"] == "reference"
    result = evaluate_run(run, physics="reference", starts=2, env_overrides={"horizon": 3})
    assert result["physics"] == "reference" and result["episodes"] == 1
    assert result["starts"]["episodes"] == 2 and "successes" in result["starts"]
    assert (run / "evaluation_mujoco_reference_starts2_custom.json").is_file()
    table = format_table([result])
    assert "perturbed starts" in table and "reference" in table and "mujoco" in table


def test_snapshots_along_a_run(tmp_path):
    from sb3_aen.workflows import train_run
    from sb3_aen.workflows.config import ConfigError
    from sb3_aen.workflows.evaluation import evaluate_run

    small = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
    run = train_run("td3", 0, 200, tmp_path / "td3", env="cooperative", model_kwargs=small, eval_freq=50,
                    snapshot_freq=100)
    snaps = sorted(int(p.name) for p in (run / "snapshots").iterdir())
    assert snaps == [100, 200]
    assert evaluate_run(run / "snapshots" / "100", out="")["num_timesteps"] == 100
    with pytest.raises(ConfigError, match="multiple of eval_freq"):
        train_run("td3", 0, 200, tmp_path / "bad", env="cooperative", model_kwargs=small, eval_freq=50,
                  snapshot_freq=75)


# -- wrong types are refused, not converted (issue 15) -----------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"delta": True}, "delta must be a number"),
        ({"horizon": float("inf")}, "horizon must be a finite number"),
        ({"horizon": 1.5}, "horizon must be a positive integer"),
        ({"control_freq": "4"}, "control_freq must be a number"),
        ({"control_freq": 0.05}, "control_freq must be between"),
        ({"render_width": -10}, "render_width must be a finite number > 0"),
        ({"render_height": "480"}, "render_height must be a number"),
        ({"angle_weight": float("nan")}, "angle_weight must be a finite number"),
    ],
)
def test_wrong_types_are_refused_before_any_scene(kwargs, match, monkeypatch):
    from sb3_aen.envs.two_arm_lift import env as env_module

    def built(*_args, **_kwargs):
        raise AssertionError("a scene was built before the kwargs were checked")

    # refused before any scene is built (a 0.05 Hz control rate used to build one for 68 s first)
    monkeypatch.setattr(env_module, "_make_backend", built)
    with pytest.raises(ValueError, match=match):
        parallel_env(**kwargs)


def test_string_and_bool_actions_are_refused(mujoco_env):
    mujoco_env.reset()
    for bad in (["0.01", "0", "0"], np.array([True, False, True])):
        with pytest.raises(ValueError, match="not numeric"):
            mujoco_env.step({"left": bad, "right": np.zeros(3)})
    genv = gym.make("sb3_aen/TwoArmLift-v0")
    genv.reset()
    with pytest.raises(ValueError, match="not numeric"):
        genv.step(["0"] * 6)


def test_gymnasium_id_and_run_configs_take_the_settings():
    from sb3_aen.workflows.run_envs import make_parallel_env, make_single_env

    genv = gym.make("sb3_aen/TwoArmLift-v0", physics="fast", grip="holding", init_noise=0.0)
    backend = genv.unwrapped.parallel.backend
    assert backend.n_substeps == 25 and backend.model.opt.noslip_iterations == 5
    single = make_single_env("two_arm_lift", "mujoco", {"physics": "fast"})
    assert single.unwrapped.parallel.backend.n_substeps == 25
    team_env = make_parallel_env("two_arm_lift", "mujoco", {"physics": "fast", "randomize": {"mass": [1.3, 1.3]}})
    assert team_env.reset(seed=0)[1]["left"]["pot_mass_scale"] == pytest.approx(1.3)


def _grip_forces(env) -> np.ndarray:
    """Sum of normal contact forces (N) between each gripper's geoms and the pot's geoms."""
    m, d = env.backend.model, env.backend.data
    pot = env.backend.index.pot_body
    forces, f6 = np.zeros(2), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        bodies = (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])
        names = (m.geom(c.geom1).name, m.geom(c.geom2).name)
        if pot not in bodies:
            continue
        for r in (0, 1):
            if any(n.startswith(f"gripper{r}_") for n in names):
                mujoco.mj_contactForce(m, d, i, f6)
                forces[r] += f6[0]
    return forces


def test_fast_physics_grips_like_the_reference():
    # With MuJoCo's refsafe on, a 10 ms step doubled the pads' contact time constant and the grippers pressed
    # ~2.5x harder (61 N vs 27 N); teams trained that way squeezed the pot and dropped it on the reference physics.
    held = {}
    for physics in ("reference", "fast"):
        env = parallel_env(physics=physics)
        env.reset()
        for _ in range(8):
            env.step({a: np.zeros(3) for a in env.agents})
        held[physics] = _grip_forces(env)
    assert np.all(held["reference"] > 10.0), held
    np.testing.assert_allclose(held["fast"], held["reference"], rtol=0.25)

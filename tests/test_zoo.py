"""The rl-zoo3 plugin: registration, the team facade rl-zoo3 drives, samplers, and rl-zoo3's own train / enjoy.

Runs use the fast cooperative lift (``sb3_aen/CooperativeLift-v0``) with tiny budgets. The rl-zoo3 commands
run in this process through :func:`sb3_aen.zoo.cli.main` (the code path of ``python -m sb3_aen.zoo``);
``tests/test_zoo_distributed.py`` starts real worker processes.
"""

from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

pytest.importorskip("rl_zoo3")
optuna = pytest.importorskip("optuna")

from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

import sb3_aen.zoo  # noqa: E402
from sb3_aen.aen_td3 import AENTD3  # noqa: E402
from sb3_aen.multiagent import Coordinator, make_views  # noqa: E402
from sb3_aen.zoo import COOPERATIVE_LIFT_ID, AENTeam, ITD3Team, TeamStructure, team_folder_of  # noqa: E402
from sb3_aen.zoo.cli import main as zoo_main  # noqa: E402
from sb3_aen.zoo.hyperparams_opt import convert_aen_td3_params, sample_aen_td3_params  # noqa: E402
from sb3_aen.zoo.team_facade import split_action_noise  # noqa: E402

th.set_num_threads(1)

TINY = dict(learning_starts=50, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[16, 16]))

# A tiny rl-zoo3 config (exercises --conf-file): 20-step episodes, small nets, short warm-up.
CONF = """
sb3_aen/CooperativeLift-v0:
  n_timesteps: 200
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 10000
  batch_size: 32
  gamma: 0.95
  learning_starts: 60
  noise_type: 'normal'
  noise_std: 0.1
  warmup_action_std: 0.3
  actor_init_scale: 0.1
  policy_kwargs: "dict(net_arch=[32, 32])"
  env_kwargs:
    horizon: 20
"""


@pytest.fixture()
def conf_file(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yml"
    path.write_text(CONF)
    return path


def _team(**kwargs) -> AENTeam:
    return AENTeam("MlpPolicy", COOPERATIVE_LIFT_ID, seed=0, **{**TINY, **kwargs})


# -- registration ---------------------------------------------------------------------------------------------
def test_register_puts_algorithms_samplers_converters_and_env_ids_into_rl_zoo3():
    from rl_zoo3 import hyperparams_opt, utils

    sb3_aen.zoo.register()
    sb3_aen.zoo.register()  # idempotent
    assert utils.ALGOS["aen_td3"] is AENTeam
    assert utils.ALGOS["itd3"] is ITD3Team
    assert utils.ALGOS["centralized_td3"] is sb3_aen.TD3
    for algo in ("aen_td3", "itd3", "aen_sac", "centralized_td3"):
        assert hyperparams_opt.HYPERPARAMS_SAMPLER[algo] is sample_aen_td3_params
        assert hyperparams_opt.HYPERPARAMS_CONVERTER[algo] is convert_aen_td3_params
    assert COOPERATIVE_LIFT_ID in gym.registry and "sb3_aen/TwoArmLift-v0" in gym.registry


def test_aen_crossq_gets_the_search_space_without_tau():
    """CrossQ has no target networks (no ``tau``): its sampler and converter leave it out; AEN-TQC keeps it."""
    pytest.importorskip("sb3_contrib")
    from rl_zoo3 import hyperparams_opt

    sb3_aen.zoo.register()
    sampler, converter = hyperparams_opt.HYPERPARAMS_SAMPLER, hyperparams_opt.HYPERPARAMS_CONVERTER
    assert sampler["aen_tqc"] is sample_aen_td3_params and converter["aen_tqc"] is convert_aen_td3_params
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    trial = study.ask()
    sampled = sampler["aen_crossq"](trial, n_actions=2, n_envs=1, additional_args={})
    assert "tau" in trial.params and "tau" not in sampled and "tau" not in converter["aen_crossq"](trial.params)
    assert sampled.keys() == sample_aen_td3_params(trial, n_actions=2, n_envs=1, additional_args={}).keys() - {"tau"}
    first = sampler["aen_crossq"], converter["aen_crossq"]
    sb3_aen.zoo.register()  # still idempotent: the same objects, so the second call finds no clash
    assert (sampler["aen_crossq"], converter["aen_crossq"]) == first


def test_register_only_adds_to_rl_zoo3s_tables(monkeypatch):
    """rl-zoo3's own entries (its td3 included) are the same objects after register(); ours only add keys."""
    from rl_zoo3 import hyperparams_opt, utils
    from stable_baselines3 import TD3 as SB3TD3

    tables = (utils.ALGOS, hyperparams_opt.HYPERPARAMS_SAMPLER, hyperparams_opt.HYPERPARAMS_CONVERTER)
    ours = set(sb3_aen.zoo.ZOO_ALGOS)
    for table in tables:  # rl-zoo3's tables as they are without sb3-aen
        for name in ours & set(table):
            monkeypatch.delitem(table, name)
    before = [dict(table) for table in tables]
    sb3_aen.zoo.register()
    sb3_aen.zoo.register()
    for table, original in zip(tables, before):
        assert set(table) == set(original) | ours
        assert all(table[name] is obj for name, obj in original.items())
    assert utils.ALGOS["td3"] is SB3TD3 and hyperparams_opt.HYPERPARAMS_SAMPLER["td3"] is hyperparams_opt.sample_td3_params


def test_register_refuses_to_replace_an_entry_of_another_object(monkeypatch):
    from rl_zoo3 import hyperparams_opt, utils

    sb3_aen.zoo.register()
    monkeypatch.setitem(hyperparams_opt.HYPERPARAMS_CONVERTER, "itd3", lambda params: params)
    monkeypatch.delitem(utils.ALGOS, "aen_td3")
    with pytest.raises(RuntimeError, match=r"HYPERPARAMS_CONVERTER already has itd3 .*never replaces"):
        sb3_aen.zoo.register()
    assert "aen_td3" not in utils.ALGOS  # nothing was changed: every table is checked first


def test_sampler_and_converter_give_the_same_hyperparameters():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(5):
        trial = study.ask()
        sampled = sample_aen_td3_params(trial, n_actions=6, n_envs=1, additional_args={})
        converted = convert_aen_td3_params(trial.params)
        noise = sampled.pop("action_noise")
        assert isinstance(noise, NormalActionNoise) and noise._mu.shape == (6,)
        assert converted.pop("noise_type") == "normal"
        np.testing.assert_allclose(noise._sigma, converted.pop("noise_std"))
        assert sampled == converted
        assert converted["gradient_steps"] == converted["train_freq"]
        assert 64 <= converted["batch_size"] <= 512 and 0.95 <= converted["gamma"] < 1
        study.tell(trial, 0.0)
    with pytest.raises(ValueError, match="not of the sb3_aen search space"):
        convert_aen_td3_params({"n_steps_pow": 3})


# -- the team facade --------------------------------------------------------------------------------------------
def test_facade_builds_one_aentd3_per_agent_and_splits_the_joint_noise():
    team = _team(action_noise=NormalActionNoise(np.zeros(2), np.array([0.1, 0.3])))
    assert list(team.models) == ["agent_0", "agent_1"]
    for k, model in enumerate(team.models.values()):
        assert type(model) is AENTD3 and model.has_aen
        assert model.action_space.shape == (1,)
        np.testing.assert_allclose(model.action_noise._sigma, [[0.1], [0.3]][k])
        assert model.seed == k  # agent k gets seed + k
    assert team.observation_space.shape == (6,) and team.action_space.shape == (2,)
    assert team.get_env().num_envs == 1 and team.get_vec_normalize_env() is None


def test_itd3_team_learners_have_no_aen():
    team = ITD3Team("MlpPolicy", COOPERATIVE_LIFT_ID, **TINY)
    assert all(type(m) is AENTD3 and not m.has_aen and m.independent for m in team.models.values())


def test_split_action_noise_slices_copies_and_refuses():
    structure = TeamStructure.from_parallel_env(gym.make(COOPERATIVE_LIFT_ID, n_agents=3).unwrapped.parallel)
    ou = split_action_noise(OrnsteinUhlenbeckActionNoise(np.zeros(3), np.array([0.1, 0.2, 0.3])), structure)
    assert [n._sigma.tolist() for n in ou.values()] == [[0.1], [0.2], [0.3]]
    assert all(isinstance(n, OrnsteinUhlenbeckActionNoise) for n in ou.values())
    same = split_action_noise(NormalActionNoise(np.zeros(1), np.ones(1)), structure)  # one agent's size: copied
    assert len({id(n) for n in same.values()}) == 3
    with pytest.raises(ValueError, match="joint action size 3"):
        split_action_noise(NormalActionNoise(np.zeros(2), np.ones(2)), structure)


def test_facade_learns_predicts_saves_and_loads(tmp_path: Path):
    team = _team()
    team.learn(120)
    assert team.num_timesteps == 120 and all(m.num_timesteps == 120 for m in team.models.values())

    env = gym.make(COOPERATIVE_LIFT_ID)
    obs, _ = env.reset(seed=3)
    action, state = team.predict(obs, deterministic=True)
    assert action.shape == (2,) and state is None
    batch = np.stack([obs, obs * 0.5])
    actions, _ = team.predict(batch, deterministic=True)
    assert actions.shape == (2, 2)
    # each agent acts on its own view only: (own, partner, shared) from the joint observation
    parts, shared = team.structure.split_observation(obs)
    x0 = np.concatenate([parts["agent_0"], parts["agent_1"], shared])
    np.testing.assert_allclose(action[:1], team.models["agent_0"].predict(x0, deterministic=True)[0])

    path = team.save(tmp_path / "run" / "model")
    assert path == tmp_path / "run" / "model.zip"
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    assert {"sb3_aen_team.json", "team/manifest.json", "team/agent_0.zip", "team/agent_1.zip"} <= names
    folder = team_folder_of(path)
    assert (folder / "agent_0.zip").is_file() and (folder / "manifest.json").is_file()
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # no temporary leftovers

    loaded = AENTeam.load(path, buffer_size=1)  # what rl-zoo3's enjoy does (no env)
    assert loaded.num_timesteps == 120
    np.testing.assert_allclose(loaded.predict(batch, deterministic=True)[0], actions, atol=1e-6)
    with pytest.raises(RuntimeError, match="loaded without an env"):
        loaded.learn(10)
    loaded.set_env(gym.make(COOPERATIVE_LIFT_ID))
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == 140 and loaded.models["agent_1"].num_timesteps == 140
    # the per-agent zips load as ordinary models, the folder as a Coordinator
    assert isinstance(AENTD3.load(folder / "agent_1.zip"), AENTD3)
    assert isinstance(Coordinator.load(folder, env=team._parallel), Coordinator)

    # load onto an env, evaluate with SB3, continue training
    on_env = AENTeam.load(path, env=COOPERATIVE_LIFT_ID, seed=1)
    mean, _ = evaluate_policy(on_env, on_env.get_env(), n_eval_episodes=2, deterministic=True, warn=False)
    assert np.isfinite(mean)
    on_env.learn(30, reset_num_timesteps=False)
    assert on_env.num_timesteps == 150

    team.save_replay_buffer(tmp_path / "rb.pkl")
    on_env.load_replay_buffer(tmp_path / "rb.pkl")
    assert on_env.models["agent_0"].replay_buffer.size() == team.models["agent_0"].replay_buffer.size()


def test_sb3_callbacks_see_the_facade_and_can_stop_the_team():
    from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

    seen = {}

    def spy(locals_, globals_):
        seen.setdefault("model", locals_["self"])
        seen["infos"] = locals_["infos"]
        return True

    team = _team()
    team.learn(10_000, callback=[spy, StopTrainingOnMaxEpisodes(max_episodes=1)])
    assert seen["model"] is team and isinstance(seen["infos"], list)
    assert 0 < team.num_timesteps <= 40  # stopped after the first episode (horizon 40)


def test_facade_refuses_what_it_cannot_train(tmp_path: Path):
    make = lambda: gym.make(COOPERATIVE_LIFT_ID)  # noqa: E731
    with pytest.raises(ValueError, match="n_envs: 1"):
        AENTeam("MlpPolicy", DummyVecEnv([make, make]), **TINY)
    with pytest.raises(ValueError, match="VecNormalize"):
        AENTeam("MlpPolicy", VecNormalize(DummyVecEnv([make])), **TINY)
    with pytest.raises(TypeError, match="not a centralized view"):
        AENTeam("MlpPolicy", "Pendulum-v1", **TINY)
    with pytest.raises(ValueError, match="differ from the team's"):
        AENTeam.load(_team().save(tmp_path / "m"), env=gym.make(COOPERATIVE_LIFT_ID, n_agents=3))
    view = make_views(gym.make(COOPERATIVE_LIFT_ID).unwrapped.parallel)["agent_0"]
    single = AENTD3(
        "MlpPolicy", view, observation_layout=view.observation_layout, partner_action_space=view.partner_action_space
    )
    single.save(tmp_path / "single.zip")
    with pytest.raises(ValueError, match="not an sb3_aen team zip"):
        AENTeam.load(tmp_path / "single.zip")


# -- rl-zoo3's own commands ------------------------------------------------------------------------------------------
def _run_dir(logs: Path, algo: str, k: int = 1) -> Path:
    return logs / algo / f"sb3_aen-CooperativeLift-v0_{k}"


def test_zoo_train_with_rl_zoo3_options_then_load_and_enjoy(tmp_path: Path, conf_file: Path, capsys):
    logs = tmp_path / "logs"
    # fmt: off
    zoo_main([
        "train", "--algo", "aen_td3", "--env", COOPERATIVE_LIFT_ID, "--conf-file", str(conf_file), "-f", str(logs),
        "--n-timesteps", "200", "--eval-freq", "100", "--eval-episodes", "2", "--save-freq", "100", "--seed", "7",
        "-tb", str(tmp_path / "tb"), "--env-kwargs", "horizon:25", "--num-threads", "1",
        "-params", "actor_view:'local'",
    ])
    # fmt: on
    run = _run_dir(logs, "aen_td3")
    final = run / "sb3_aen-CooperativeLift-v0.zip"
    for name in ("best_model.zip", "rl_model_100_steps.zip", "rl_model_200_steps.zip", "evaluations.npz", "0.monitor.csv"):
        assert (run / name).is_file(), name
    assert final.is_file() and (run / "sb3_aen-CooperativeLift-v0_team" / "agent_1.zip").is_file()
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [100, 200]
    assert evaluations["ep_lengths"].max() <= 25  # --env-kwargs (horizon 25, not the conf's 20 or the default 40)
    tb_runs = sorted(p.name for p in (tmp_path / "tb" / "sb3_aen-CooperativeLift-v0").iterdir())
    assert tb_runs == ["AENTD3_agent_0_1", "AENTD3_agent_1_1"]
    meta = json.loads(zipfile.ZipFile(final).read("sb3_aen_team.json"))
    assert meta["num_timesteps"] == 200 and meta["algorithm"] == "AENTD3"
    # the conf file's values reached every learner
    team = AENTeam.load(final, env=gym.make(COOPERATIVE_LIFT_ID, horizon=25))
    model = team.models["agent_0"]
    assert model.batch_size == 32 and model.warmup_action_std == 0.3 and model.policy.net_arch == [32, 32]
    # -params reached every learner too: local actors read the whole view (6 entries: own, partner, shared)
    assert all(m.actor_view == "local" for m in team.models.values())
    assert model.policy.actor.features_extractor.indices == list(range(6))
    mean, _ = evaluate_policy(team, team.get_env(), n_eval_episodes=3, deterministic=True, warn=False)
    assert np.isfinite(mean)

    capsys.readouterr()
    zoo_main(["enjoy", "--algo", "aen_td3", "--env", COOPERATIVE_LIFT_ID, "-f", str(logs), "-n", "60", "--deterministic"])
    out = capsys.readouterr().out
    assert "Mean reward:" in out
    lengths = [int(line.split()[-1]) for line in out.splitlines() if line.startswith("Episode Length")]
    assert lengths and max(lengths) <= 25


def test_zoo_trains_the_centralized_td3_baseline(tmp_path: Path, conf_file: Path):
    from stable_baselines3 import TD3 as SB3TD3

    logs = tmp_path / "logs"
    zoo_main(["train", "--algo", "centralized_td3", "--env", COOPERATIVE_LIFT_ID, "--conf-file", str(conf_file),
              "-f", str(logs), "-n", "100", "--eval-freq", "-1", "--seed", "0", "--num-threads", "1"])  # fmt: skip
    final = _run_dir(logs, "centralized_td3") / "sb3_aen-CooperativeLift-v0.zip"
    model = sb3_aen.TD3.load(final)
    assert model.warmup_action_std == 0.3 and model.observation_space.shape == (6,)
    assert isinstance(SB3TD3.load(final), SB3TD3)  # an ordinary TD3 zip


def test_zoo_optimize_two_trials_then_train_trial_0(tmp_path: Path, conf_file: Path):
    logs, storage = tmp_path / "logs", tmp_path / "studies" / "coop.log"
    # fmt: off
    common = ["--algo", "aen_td3", "--env", COOPERATIVE_LIFT_ID, "--conf-file", str(conf_file), "-f", str(logs),
              "--num-threads", "1", "--storage", str(storage), "--study-name", "coop"]
    zoo_main(["train", *common, "-n", "100", "-optimize", "--n-trials", "2", "--n-evaluations", "1", "--eval-episodes", "2",
              "--sampler", "random", "--pruner", "median", "--no-optim-plots", "--seed", "1"])
    # fmt: on
    study = optuna.load_study(
        study_name="coop", storage=optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage)))
    )
    trials = study.get_trials(states=(optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED))
    assert len(trials) == 2
    assert list((logs / "aen_td3").glob("report_sb3_aen-CooperativeLift-v0_2-trials-100-random-median_*.csv"))

    # Trial 0's values train a three-agent team: the conf's env_kwargs must reach the eval env too (rl-zoo3
    # 2.9 alone evaluates on the default two-agent env unless --env-kwargs is given, and predict would fail).
    three = conf_file.with_name("three.yml")
    three.write_text(CONF.replace("horizon: 20", "horizon: 20\n    n_agents: 3"))
    common[common.index(str(conf_file))] = str(three)
    zoo_main(["train", *common, "-n", "100", "--trial-id", "0", "--eval-freq", "50", "--eval-episodes", "1", "--seed", "2"])
    expected = convert_aen_td3_params(study.trials[0].params)
    run = sorted((logs / "aen_td3").glob("sb3_aen-CooperativeLift-v0_*"), key=lambda p: int(p.name.rsplit("_", 1)[1]))[-1]
    assert np.load(run / "evaluations.npz")["timesteps"].tolist() == [50, 100]
    team = AENTeam.load(run / "sb3_aen-CooperativeLift-v0.zip")
    assert list(team.models) == ["agent_0", "agent_1", "agent_2"]
    model = team.models["agent_0"]
    assert model.batch_size == expected["batch_size"] and model.gradient_steps == expected["gradient_steps"]
    assert model.policy.net_arch == expected["policy_kwargs"]["net_arch"]
    np.testing.assert_allclose(model.gamma, expected["gamma"])
    np.testing.assert_allclose(model.action_noise._sigma, expected["noise_std"])


def test_zoo_trial_id_needs_a_study(tmp_path: Path, conf_file: Path):
    with pytest.raises(ValueError, match="--trial-id needs --storage and --study-name"):
        zoo_main(["train", "--algo", "aen_td3", "--env", COOPERATIVE_LIFT_ID, "--conf-file", str(conf_file),
                  "-f", str(tmp_path), "--trial-id", "1"])  # fmt: skip


def test_zoo_train_defaults_to_one_torch_thread(monkeypatch):
    import rl_zoo3.train

    from sb3_aen.zoo.cli import main as zoo_main

    seen = []
    monkeypatch.setattr(rl_zoo3.train, "train", lambda: seen.append(list(sys.argv)))
    zoo_main(["train", "--algo", "td3", "--env", "Pendulum-v1"])
    zoo_main(["train", "--algo", "td3", "--env", "Pendulum-v1", "--num-threads", "2"])
    first, second = seen
    assert first[first.index("--num-threads") + 1] == "1"  # not torch's one-per-core default (oversubscribes)
    assert second.count("--num-threads") == 1 and second[second.index("--num-threads") + 1] == "2"


def test_zoo_train_reads_our_presets_for_our_algorithms_only(monkeypatch):
    import rl_zoo3
    import rl_zoo3.train

    from sb3_aen import presets

    seen = []
    monkeypatch.setattr(rl_zoo3.train, "train", lambda: seen.append(list(sys.argv)))

    def conf(algo: str, env_id: str) -> str | None:
        zoo_main(["train", "--algo", algo, "--env", env_id])
        argv = seen.pop()
        return argv[argv.index("--conf-file") + 1] if "--conf-file" in argv else None

    assert conf("aen_td3", COOPERATIVE_LIFT_ID) == str(presets.path("aen_td3.yml"))
    assert conf("aen_sac", "sb3_aen/TwoArmLift-v0") == str(presets.path("aen_sac.yml"))
    assert conf("centralized_td3", "sb3_aen/TwoArmLift-v0") == str(presets.path("td3.yml"))
    # our TD3 on an env our preset does not list: rl-zoo3's own td3 hyperparameters (SB3's TD3 arguments fit it)
    assert conf("centralized_td3", "Pendulum-v1") == str(Path(rl_zoo3.__file__).resolve().parent / "hyperparams" / "td3.yml")
    assert conf("td3", "Pendulum-v1") is None  # rl-zoo3's td3: rl-zoo3's own file, as `python -m rl_zoo3.train`
    with pytest.raises(SystemExit, match="--algo centralized_td3"):  # rl-zoo3's td3 knows none of our envs
        zoo_main(["train", "--algo", "td3", "--env", "sb3_aen/TwoArmLift-v0"])


def test_enjoy_picks_the_latest_experiment_that_has_a_model(tmp_path, capsys):
    from sb3_aen.zoo.cli import latest_experiment_with_model
    from sb3_aen.zoo.cli import main as zoo_main

    root = tmp_path / "logs" / "aen_td3"
    for k in (1, 2, 3):
        (root / f"sb3_aen-CooperativeLift-v0_{k}").mkdir(parents=True)
    (root / "sb3_aen-CooperativeLift-v0_1" / "sb3_aen-CooperativeLift-v0.zip").write_bytes(b"")
    (root / "sb3_aen-CooperativeLift-v0_2" / "best_model.zip").write_bytes(b"")  # 3: an -optimize leftover
    assert latest_experiment_with_model(tmp_path / "logs", "aen_td3", "sb3_aen/CooperativeLift-v0") == 1
    assert latest_experiment_with_model(tmp_path / "logs", "aen_td3", "sb3_aen/CooperativeLift-v0", best=True) == 2
    with pytest.raises(SystemExit, match="no trained model under"):
        zoo_main(["enjoy", "--algo", "td3", "--env", "sb3_aen/CooperativeLift-v0", "-f", str(tmp_path / "logs")])

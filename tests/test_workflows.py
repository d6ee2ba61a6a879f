"""sb3_aen.workflows: hyperparameter loading, run folders, train/finetune/resume/evaluate/plot/seeds (tiny budgets)."""

from __future__ import annotations

import json
import os
import shutil
import signal

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_aen.workflows import config as cfgmod
from sb3_aen.workflows.config import ConfigError, load_hyperparams, parse_overrides
from sb3_aen.workflows.evaluation import evaluate_checkpoint, evaluate_run
from sb3_aen.workflows.io import read_csv
from sb3_aen.workflows.plotting import plot_runs
from sb3_aen.workflows.runs import RunError, read_run
from sb3_aen.workflows.seeds import parse_seeds, run_seeds
from sb3_aen.workflows.training import finetune_run, train_run

th.set_num_threads(1)

# Two-arm lift runs: 10-step episodes, a few gradient steps, small nets.
LIFT = dict(
    env_kwargs={"horizon": 10},
    model_kwargs={"learning_starts": 10, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}},
)
COOP = dict(env="cooperative", model_kwargs={"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    td3 = train_run("td3", 0, 30, root / "td3", eval_freq=15, **LIFT)
    team = train_run("aen_td3", 1, 20, root / "aen", eval_freq=0, **LIFT)
    return {"root": root, "td3": td3, "team": team}


# -- hyperparameters ------------------------------------------------------------------------------------------
def test_hyperparams_files_are_read_like_rl_zoo3():
    cfg = load_hyperparams("aen_td3")
    assert cfg.env_id == "sb3_aen/TwoArmLift-v0" and cfg.timesteps and cfg.policy == "MlpPolicy"
    assert isinstance(cfg.model_kwargs["policy_kwargs"], dict) and "net_arch" in cfg.model_kwargs["policy_kwargs"]
    assert (
        "n_timesteps" not in cfg.model_kwargs and "noise_type" not in cfg.model_kwargs and "env_kwargs" not in cfg.model_kwargs
    )
    assert cfg.env_kwargs.get("shared_features")  # True or a list of feature names
    noise = cfg.make_action_noise(3)
    assert noise is not None and np.allclose(noise._sigma, cfg.noise_std)  # rescaled units, as rl-zoo3


def test_overrides_parse_yaml_values_and_reach_nested_keys():
    over = parse_overrides(
        [
            "learning_rate=3e-4",
            "env_kwargs.delta=0.015",
            "train_freq=[1, episode]",
            "policy_kwargs=dict(net_arch=[32])",
            "noise_type=normal",
        ]
    )
    assert over["learning_rate"] == 3e-4 and over["env_kwargs.delta"] == 0.015
    cfg = load_hyperparams("td3", overrides=over)
    assert cfg.model_kwargs["learning_rate"] == 3e-4
    assert cfg.env_kwargs["delta"] == 0.015 and cfg.env_kwargs["shared_features"]
    assert cfg.model_kwargs["train_freq"] == (1, "episode")
    assert cfg.model_kwargs["policy_kwargs"] == {"net_arch": [32]}
    lin = load_hyperparams("td3", overrides={"learning_rate": "lin_1e-3"}).model_kwargs["learning_rate"]
    assert lin(0.5) == pytest.approx(5e-4)


@pytest.mark.parametrize("algo", ["aen_td3", "td3"])
def test_scripted_warmup_fills_the_buffer_with_lifts(tmp_path, algo):
    # warmup_policy: scripted, on the real lift: one full 200-step warm-up episode per learner layout
    small = {"buffer_size": 1000, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
    # from the nominal start (the presets train from perturbed ones, init_noise 1.0, where the tilt bound is looser)
    run = train_run(algo, 0, 200, tmp_path / algo, model_kwargs=small, eval_freq=0,
                    overrides=["warmup_policy=scripted", "learning_starts=200", "env_kwargs.init_noise=0"])
    episode = read_csv(run / "episodes.csv")[0]
    assert int(episode["length"]) == 200 and not int(episode["safety_stop"])
    assert float(episode["max_height"]) > 1.3  # the pot is lifted, with N(0, 0.1) noise on every action
    assert float(episode["max_tilt"]) < 0.1
    assert json.loads((run / "config.json").read_text())["hyperparams"]["warmup_policy"] == "scripted"


def test_a_run_resumed_during_the_scripted_warmup_keeps_warming_up_on_the_lift(tmp_path):
    from sb3_aen.workflows.runs import write_manifest
    from sb3_aen.workflows.training import resume_run

    small = {"buffer_size": 1000, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
    run = train_run("aen_td3", 0, 20, tmp_path / "run", env_kwargs={"horizon": 10}, model_kwargs=small, eval_freq=0,
                    overrides=["warmup_policy=scripted", "learning_starts=1000"])
    manifest = read_run(run).manifest
    write_manifest(run, {**manifest, "status": "interrupted", "timesteps": 40})  # as if stopped at step 20 of 40
    resume_run(run, eval_freq=0)
    episodes = read_csv(run / "episodes.csv")
    assert [int(e["timesteps"]) for e in episodes] == [10, 20, 30, 40]
    # 10 scripted steps raise the pot to 0.891 m; N(0, 0.1) warm-up actions alone leave it at 0.870 m
    assert all(float(e["max_height"]) > 0.88 for e in episodes)


def test_warmup_policy_is_checked():
    with pytest.raises(ConfigError, match="warmup_policy must be one of scripted"):
        load_hyperparams("aen_td3", overrides=["warmup_policy=demo"])
    for algo in ("aen_td3", "td3", "itd3"):  # the lift's settings warm up on the scripted lift, with the BC term
        cfg = load_hyperparams(algo)
        assert cfg.warmup_policy == "scripted" and cfg.model_kwargs["actor_bc_weight"] == 0.4
    assert load_hyperparams("aen_td3", overrides=["warmup_policy=none"]).warmup_policy is None
    with pytest.raises(ConfigError, match="two_arm_lift env only"):
        train_run("td3", 0, 10, "unused", env="cooperative", overrides=["warmup_policy=scripted"], eval_freq=0)


def test_partner_action_observation_override_reaches_the_team():
    # the command docs/RESULTS.md gives for the observed-action AEN variant (Python and YAML spellings)
    for spelling in ("dict(indices=[7,8,9],dt=0.25)", "{indices: [7, 8, 9], dt: 0.25}"):
        over = parse_overrides(["aen_objective=q+observed", f"partner_action_observation={spelling}"])
        cfg = load_hyperparams("aen_td3", overrides=over)
        assert cfg.model_kwargs["aen_objective"] == "q+observed"
        assert cfg.model_kwargs["partner_action_observation"] == {"indices": [7, 8, 9], "dt": 0.25}


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["normalize=true"], "normalize"),
        (["frame_stack=4"], "frame_stack"),
        (["not_a_param=1"], "unknown hyperparameter"),
        (["policy_kwargs=dict(net_arch="], "policy_kwargs"),
        (["noise_type=pink"], "noise_type"),
        (["novalue"], "key=value"),
    ],
)
def test_bad_hyperparams_are_refused(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_hyperparams("aen_td3", overrides=overrides)


def test_bad_names_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="unknown algorithm"):
        load_hyperparams("ppo")
    with pytest.raises(ConfigError, match="unknown env"):
        load_hyperparams("td3", env="walker")
    with pytest.raises(ConfigError, match="unknown backend"):
        train_run("td3", 0, 10, tmp_path / "x", backend="bullet")
    assert not (tmp_path / "x").exists()
    (tmp_path / "h.yml").write_text("other/Env-v0:\n  n_timesteps: 10\n")
    with pytest.raises(ConfigError, match="no entry"):
        load_hyperparams("td3", path=tmp_path / "h.yml")
    with pytest.raises(ConfigError, match="n-envs"):
        train_run("aen_td3", 0, 10, tmp_path / "y", n_envs=2, **COOP)
    assert not (tmp_path / "y").exists()


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("0,2,5-6") == [0, 2, 5, 6]
    for bad in ("a", "3-1", "1,1", ""):
        with pytest.raises(ConfigError):
            parse_seeds(bad)


# -- run folders ----------------------------------------------------------------------------------------------
def test_train_writes_a_complete_run_folder(runs):
    for key, model in (("td3", "model.zip"), ("team", "team")):
        path = runs[key]
        for name in (
            "run.json",
            "config.json",
            "config.yml",
            "episodes.csv",
            "evaluations.csv",
            "evaluations.json",
            model,
            "tb",
        ):
            assert (path / name).exists(), (key, name)
        run = read_run(path)
        assert run.status == "complete" and run.num_timesteps in (20, 30)
        rows = read_csv(path / "episodes.csv")
        assert rows and {
            "episode",
            "timesteps",
            "return",
            "length",
            "final_height",
            "max_height",
            "max_tilt",
            "safety_stop",
            "success",
        } <= set(rows[0])
        cfg = json.loads((path / "config.json").read_text())
        assert cfg["env_kwargs"]["horizon"] == 10 and cfg["seed"] == run.seed
    evals = json.loads((runs["td3"] / "evaluations.json").read_text())["evaluations"]
    assert [e["timesteps"] for e in evals] == [15, 30]
    assert any(p.name.startswith("train") for p in (runs["team"] / "tb").iterdir())
    assert (runs["team"] / "team" / "left.zip").is_file() and (runs["team"] / "team" / "right.zip").is_file()
    # the best noise-free evaluation's checkpoint, itself a run folder (evaluate / export / finetune RUN/best)
    for key in ("td3", "team"):
        run, best = read_run(runs[key]), read_run(runs[key] / "best")
        assert best.manifest["best_of_run"] and best.num_timesteps == run.manifest["best_evaluation"]["timesteps"]
        assert best.manifest["final_evaluation"] == run.manifest["best_evaluation"] and best.seed == run.seed
        assert best.num_timesteps in (15, 20, 30) and best.config == run.config, key
        assert evaluate_run(runs[key] / "best")["return"] == best.manifest["final_evaluation"]["return"], key
        # the run's final evaluation is the saved checkpoint's (not the weights one update before it)
        assert evaluate_run(runs[key])["return"] == run.manifest["final_evaluation"]["return"], key


def test_config_yml_reproduces_the_run(runs, tmp_path):
    import yaml

    data = yaml.safe_load((runs["td3"] / "config.yml").read_text())
    entry = data["sb3_aen/TwoArmLift-v0"]
    assert entry["env_kwargs"]["horizon"] == 10
    cfg = load_hyperparams("td3", path=runs["td3"] / "config.yml")
    assert cfg.env_kwargs["horizon"] == 10


def test_existing_run_is_never_overwritten(runs):
    before = (runs["td3"] / "run.json").read_text()
    with pytest.raises(RunError, match="already exists"):
        train_run("td3", 0, 10, runs["td3"], **LIFT)
    assert (runs["td3"] / "run.json").read_text() == before


def test_evaluate_run_and_bare_checkpoints(runs):
    res = evaluate_run(runs["td3"])
    assert res["episodes"] == 1 and res["final_height"] > 0.8 and len(res["episode_records"][0]["heights"]) >= 2
    assert (runs["td3"] / "evaluation.json").is_file()
    team = evaluate_run(runs["team"], delta=0.01)
    assert team["delta"] == 0.01 and team["algo"] == "aen_td3"
    shared = read_run(runs["td3"]).env_kwargs["shared_features"]
    bare = evaluate_checkpoint(runs["td3"] / "model.zip", env_kwargs={"shared_features": shared, "horizon": 5})
    assert bare["episodes"] == 1
    with pytest.raises(ConfigError, match="checkpoint observes"):
        evaluate_checkpoint(runs["td3"] / "model.zip", env_kwargs={"shared_features": False, "horizon": 5})
    with pytest.raises(ConfigError, match=r"agent 'left': the checkpoint observes Box\(1[4-9],\).*Box\(12,\)"):
        evaluate_run(runs["team"], env_overrides={"shared_features": False})
    with pytest.raises(RunError, match="one agent of a team"):
        evaluate_checkpoint(runs["team"] / "team" / "left.zip")


def test_bad_run_folders_are_refused(runs, tmp_path):
    import shutil

    with pytest.raises(RunError, match="does not exist"):
        read_run(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunError, match=r"run\.json is missing"):
        read_run(tmp_path / "empty")
    old = tmp_path / "old"
    shutil.copytree(runs["td3"], old)
    manifest = json.loads((old / "run.json").read_text())
    manifest.update(format_version=99, sb3_aen_version="9.0")
    (old / "run.json").write_text(json.dumps(manifest))
    with pytest.raises(RunError, match="another sb3-aen version"):
        read_run(old)
    broken = tmp_path / "broken"
    shutil.copytree(runs["team"], broken)
    os.remove(broken / "team" / "right.zip")
    with pytest.raises(RunError, match=r"right\.zip"):
        read_run(broken)


def test_finetune_tightens_delta_stage_by_stage(runs, tmp_path):
    out = finetune_run(runs["td3"], deltas=(0.015, 0.01), timesteps=12, out_dir=tmp_path / "ft", refill_steps=5, eval_freq=0)
    run = read_run(out)
    assert run.manifest["parent"] == str(runs["td3"]) and run.num_timesteps == 30 + 24
    assert [s["delta"] for s in run.manifest["stages"]] == [0.015, 0.01]
    assert (out / "stages" / "delta_0.015" / "model.zip").is_file()
    # each stage is a run folder of its own, at its own limit: evaluate judges a stage as it was at its end
    stage = read_run(out / "stages" / "delta_0.015")
    assert stage.status == "complete" and stage.num_timesteps == 30 + 12 and stage.env_kwargs["delta"] == 0.015
    assert stage.manifest["stage_of_run"] is True and "stages" not in stage.manifest
    assert read_run(out / "stages" / "delta_0.01").num_timesteps == run.num_timesteps
    assert evaluate_run(out / "stages" / "delta_0.015", out="")["episodes"] == 1
    assert not list((out / "stages").glob(".*"))  # no half-built stage folder left beside them
    deltas = {float(r["delta"]) for r in read_csv(out / "episodes.csv")}
    assert deltas <= {0.015, 0.01} and 0.01 in deltas
    assert run.env_kwargs["delta"] == 0.01  # evaluate/export use the final limit
    for bad in ((0.0,), (-0.01,), ()):
        with pytest.raises(ConfigError):
            finetune_run(runs["td3"], deltas=bad, timesteps=5, out_dir=tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_finetune_with_force_limits_sets_them_stage_by_stage(runs, tmp_path):
    """Issue 27: --force-limit gives each stage its handle-force limit beside its delta (a tiny one trips at once)."""
    out = finetune_run(runs["team"], deltas=(0.015, 0.01), timesteps=8, out_dir=tmp_path / "ftforce", refill_steps=4,
                       eval_freq=0, force_limits=[1000.0, 1e-3])
    run = read_run(out)
    assert [(s["delta"], s["force_limit"]) for s in run.manifest["stages"]] == [(0.015, 1000.0), (0.01, 1e-3)]
    assert run.manifest["force_limits"] == [1000.0, 1e-3] and run.env_kwargs["force_limit"] == 1e-3
    assert (out / "stages" / "delta_0.01_force_0.001" / "team" / "manifest.json").is_file()
    first = read_run(out / "stages" / "delta_0.015_force_1000")
    assert (first.env_kwargs["delta"], first.env_kwargs["force_limit"]) == (0.015, 1000.0)
    assert first.config["hyperparams"]["env_kwargs"]["force_limit"] == 1000.0
    rows = read_csv(out / "episodes.csv")
    # the second stage's 1 mN limit ends every one of its episodes on the first step, as a force stop
    late = [r for r in rows if float(r["delta"]) == 0.01]
    assert late and all(r["force_stop"] == "1" and r["safety_stop"] == "0" and r["length"] == "1" for r in late)
    assert not any(r["force_stop"] == "1" for r in rows if float(r["delta"]) == 0.015)
    for bad in ([0.0], [-5.0], [10.0, 20.0, 30.0]):
        with pytest.raises(ConfigError, match="force"):
            finetune_run(runs["team"], deltas=(0.015, 0.01), timesteps=5, out_dir=tmp_path / "badforce", force_limits=bad)
    assert not (tmp_path / "badforce").exists()


def test_finetune_a_team(runs, tmp_path):
    out = finetune_run(runs["team"], deltas=(0.015,), timesteps=8, out_dir=tmp_path / "ftteam", refill_steps=4, eval_freq=0)
    assert read_run(out).num_timesteps == 28
    assert (out / "team" / "manifest.json").is_file()


def test_a_team_finetune_is_reproducible(runs, tmp_path):
    """The same parent and settings give the same fine-tuned weights (a loaded team used to start unseeded)."""
    from sb3_aen.multiagent import Coordinator

    outs = [finetune_run(runs["team"], deltas=(0.015,), timesteps=12, out_dir=tmp_path / f"ft{k}", refill_steps=4,
                         eval_freq=0) for k in range(2)]
    a, b = (Coordinator.load(o / "team", device="cpu", load_replay_buffers=False) for o in outs)
    for agent in a.models:
        assert a.models[agent]._n_updates == b.models[agent]._n_updates > 0
        pa, pb = a.models[agent].policy.state_dict(), b.models[agent].policy.state_dict()
        assert all(th.equal(pa[k], pb[k]) for k in pa), agent


def test_a_finetune_that_cannot_train_says_so(runs, tmp_path):
    """Issue 19: a fine-tune shorter than its refill trains no gradient step; it warns, and the policy is the parent's."""
    from sb3_aen.workflows.evaluation import load_run_policy
    from sb3_aen.workflows.run_envs import make_single_env

    with pytest.warns(RuntimeWarning, match="at most one gradient step"):
        # two stages of 5 inside one refill of 11: the second stage used to resume training (issue 19 item 9)
        out = finetune_run(runs["td3"], deltas=(0.015, 0.01), timesteps=5, out_dir=tmp_path / "short", refill_steps=11,
                           eval_freq=0)
    env = make_single_env("two_arm_lift", "mujoco", read_run(out).env_kwargs)
    parent, child = (load_run_policy(read_run(r), env) for r in (runs["td3"], out))
    assert child._n_updates == parent._n_updates
    assert all(th.equal(a, b) for a, b in zip(parent.actor.parameters(), child.actor.parameters()))


def test_plot_runs_writes_pngs(runs, tmp_path):
    files = plot_runs([runs["td3"], runs["team"]], tmp_path / "fig", smooth=1, scripted=False)
    names = {p.name for p in files}
    assert {"learning_curves.png", "eval_curves.png", "height_trajectories.png"} <= names
    assert all(p.stat().st_size > 1000 for p in files)


def test_seeds_run_in_parallel_and_resume_skips_finished_seeds(tmp_path):
    summary = run_seeds("aen_td3", "0-1", tmp_path, jobs=2, timesteps=60, eval_freq=0, verbose=0, **COOP)
    assert summary["n"] == 2 and summary["complete"] == 2
    assert (tmp_path / "seeds_aen_td3.json").is_file()
    stamp = (tmp_path / "aen_td3_seed0" / "run.json").stat().st_mtime
    with pytest.raises(RunError, match="--resume"):
        run_seeds("aen_td3", "0-1", tmp_path, jobs=1, timesteps=60, verbose=0, **COOP)
    # a broken seed (no checkpoint) is rerun, the finished one is kept as it is
    os.remove(tmp_path / "aen_td3_seed1" / "team" / "agent_0.zip")
    again = run_seeds("aen_td3", "0-1", tmp_path, jobs=1, timesteps=60, resume=True, eval_freq=0, verbose=0, **COOP)
    assert again["n"] == 2 and again["complete"] == 2 and again["successes"] in (0, 1, 2)
    assert (tmp_path / "aen_td3_seed0" / "run.json").stat().st_mtime == stamp
    assert (tmp_path / "aen_td3_seed1" / "team" / "agent_0.zip").is_file()


class _SignalAt(BaseCallback):
    """Sends this process a real signal at step ``at``: the one interrupt path, as a scheduler's SIGTERM takes it."""

    def __init__(self, at: int, signum: int = signal.SIGTERM) -> None:
        super().__init__()
        self.at, self.signum, self.sent = at, signum, False

    def _on_step(self) -> bool:
        if not self.sent and self.num_timesteps >= self.at:
            self.sent = True
            os.kill(os.getpid(), self.signum)
        return True


def _buffer_sizes(learner) -> dict:
    return {agent: model.replay_buffer.size() for agent, model in learner.models.items()}


# issue 40: AEN-CrossQ (sb3-contrib's CrossQ per arm) too, Ctrl-C on the MuJoCo lift, and every kind keeps its
# buffers through the resume
LIFT_WITH_COOP_MODEL = dict(env="two_arm_lift", env_kwargs={"horizon": 10}, model_kwargs=COOP["model_kwargs"])


@pytest.mark.parametrize("algo,signum,where", [("td3", signal.SIGTERM, COOP), ("aen_td3", signal.SIGINT, COOP),
                                               ("aen_crossq", signal.SIGINT, LIFT_WITH_COOP_MODEL),
                                               ("aen_crossq", signal.SIGTERM, COOP)])
def test_resume_an_interrupted_run(tmp_path, monkeypatch, algo, signum, where):
    """A real SIGTERM / Ctrl-C stops either kind of learner at a step boundary with a resumable checkpoint, whose
    replay buffers the resume loads whole and trains on to the requested total."""
    if algo == "aen_crossq":
        pytest.importorskip("sb3_contrib")
    from sb3_aen.common.interrupts import TrainingInterrupted
    from sb3_aen.workflows import training
    from sb3_aen.workflows.training import TrainingStopped, resume_run

    real = training._callbacks

    def with_signal(*args, **kwargs):
        cbs, evaluator = real(*args, **kwargs)
        return [*cbs, _SignalAt(40, signum)], evaluator

    monkeypatch.setattr(training, "_callbacks", with_signal)
    with pytest.raises(TrainingStopped) as stopped:
        train_run(algo, 0, 80, tmp_path / "r", eval_freq=0, **where)
    assert isinstance(stopped.value, TrainingInterrupted) and stopped.value.signum == signum
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored
    run = read_run(tmp_path / "r")
    assert run.status == "interrupted" and run.num_timesteps == 40
    if algo == "td3":  # issue 28 item 1: the checkpoint holds every step it counts (it used to hold 39 of 40)
        from sb3_aen.td3 import TD3

        model = TD3.load(run.model_path, device="cpu")
        model.load_replay_buffer(run.path / "replay_buffer.pkl")
        assert model.num_timesteps == 40 and model.replay_buffer.size() == 40
    else:
        from sb3_aen.multiagent.team_checkpoint import load_team

        manifest, _env, models = load_team(run.path / "team", load_replay_buffers=True)
        assert manifest["num_timesteps"] == 40 and {m.replay_buffer.size() for m in models.values()} == {40}
    monkeypatch.setattr(training, "_callbacks", real)
    loaded, real_load = [], training._load_learner

    def recording(*args, **kwargs):
        loaded.append(real_load(*args, **kwargs))
        sizes_at_load.update(_buffer_sizes(loaded[-1]))
        return loaded[-1]

    sizes_at_load: dict = {}
    monkeypatch.setattr(training, "_load_learner", recording)
    resume_run(tmp_path / "r", eval_freq=0)
    run = read_run(tmp_path / "r")
    assert run.status == "complete" and run.num_timesteps == 80
    assert set(sizes_at_load.values()) == {40} and set(_buffer_sizes(loaded[0]).values()) == {80}, sizes_at_load
    assert not (tmp_path / "r" / "replay_buffer.pkl").exists()
    with pytest.raises(RunError, match="complete"):
        resume_run(tmp_path / "r")


def _interrupted_at_40_of_80(tmp_path, monkeypatch, algo, folder):
    from sb3_aen.workflows import training
    from sb3_aen.workflows.training import TrainingStopped

    real = training._callbacks

    def with_signal(*args, **kwargs):
        cbs, evaluator = real(*args, **kwargs)
        return [*cbs, _SignalAt(40, signal.SIGTERM)], evaluator

    monkeypatch.setattr(training, "_callbacks", with_signal)
    with pytest.raises(TrainingStopped):
        train_run(algo, 0, 80, folder, eval_freq=0, **COOP)
    monkeypatch.setattr(training, "_callbacks", real)
    return folder


def _cut_team_save_between_its_renames(run):
    import shutil

    team = run / "team"
    shutil.copytree(team, run / ".team.tmp-1")  # the new checkpoint, complete (its manifest is written last)
    os.rename(team, run / ".team.old-1")  # killed right after the first of the two renames


def test_a_team_save_cut_between_its_renames_resumes(tmp_path, monkeypatch):
    """Issue 28 item 2: `train --resume` repairs the checkpoint before reading it; `seeds --resume` resumes it."""
    from sb3_aen.workflows.training import resume_run

    run = _interrupted_at_40_of_80(tmp_path, monkeypatch, "aen_td3", tmp_path / "r")
    _cut_team_save_between_its_renames(run)
    with pytest.warns(RuntimeWarning, match="restored team/ from .team.tmp-1"):
        resume_run(run, eval_freq=0)
    info = read_run(run)
    assert info.status == "complete" and info.num_timesteps == 80 and info.manifest["resumed_from"] == 40
    assert not list(run.glob(".team.*"))

    seeds_root = tmp_path / "study"
    seed = _interrupted_at_40_of_80(tmp_path, monkeypatch, "aen_td3", seeds_root / "aen_td3_seed0")
    _cut_team_save_between_its_renames(seed)
    with pytest.warns(RuntimeWarning):
        summary = run_seeds("aen_td3", "0", seeds_root, jobs=1, timesteps=80, resume=True, eval_freq=0, verbose=0,
                            **COOP)
    assert summary["complete"] == 1
    assert read_run(seed).manifest.get("resumed_from") == 40  # continued, not deleted and retrained


def test_seeds_resume_continues_a_killed_run_with_a_valid_checkpoint(tmp_path, monkeypatch):
    """Issue 28 item 3: status `running` (SIGKILL after the checkpoint was committed) is resumed, not retrained."""
    seeds_root = tmp_path / "study"
    seed = _interrupted_at_40_of_80(tmp_path, monkeypatch, "td3", seeds_root / "td3_seed0")
    manifest = json.loads((seed / "run.json").read_text())
    manifest["status"] = "running"  # the process died before it could say "interrupted"
    (seed / "run.json").write_text(json.dumps(manifest))
    summary = run_seeds("td3", "0", seeds_root, jobs=1, timesteps=80, resume=True, eval_freq=0, verbose=0, **COOP)
    assert summary["complete"] == 1
    info = read_run(seed)
    assert info.manifest.get("resumed_from") == 40 and info.num_timesteps == 80


def test_a_resume_keeps_the_runs_evaluation_schedule(tmp_path, monkeypatch):
    """Issue 28: `train --resume` used the command's default --eval-freq (5000) instead of the run's."""
    from sb3_aen.workflows import training
    from sb3_aen.workflows.training import TrainingStopped, resume_run

    real = training._callbacks

    def with_signal(*args, **kwargs):
        cbs, evaluator = real(*args, **kwargs)
        return [*cbs, _SignalAt(40, signal.SIGTERM)], evaluator

    monkeypatch.setattr(training, "_callbacks", with_signal)
    with pytest.raises(TrainingStopped):
        train_run("td3", 0, 80, tmp_path / "r", eval_freq=20, **COOP)
    monkeypatch.setattr(training, "_callbacks", real)
    assert read_run(tmp_path / "r").manifest["eval_freq"] == 20
    resume_run(tmp_path / "r")
    steps = [int(r["timesteps"]) for r in read_csv(tmp_path / "r" / "evaluations.csv")]
    assert steps == [20, 40, 60, 80]


def test_module_constants_are_consistent():
    assert set(cfgmod.ALGOS) == {"aen_td3", "itd3", "aen_sac", "aen_tqc", "aen_crossq", "td3"}
    assert cfgmod.BACKENDS == ("mujoco", "robosuite")


# -- sharing a run ---------------------------------------------------------------------------------------------------
def test_share_restamps_the_team_digests_and_refuses_a_swapped_team(runs, tmp_path):
    """The copy's zips are rewritten (tensorboard_log cleared), so its manifest records their new digests; a source
    whose zips are not the ones its manifest recorded is refused, not laundered into a copy that would load."""
    from sb3_aen.multiagent.team_checkpoint import sha256_of
    from sb3_aen.workflows.share import share_run

    out = share_run(runs["team"], tmp_path / "copy")
    files = json.loads((out / "team" / "manifest.json").read_text())["files"]
    assert all(e["sha256"] == sha256_of(out / "team" / e["model"]) for e in files.values())
    assert read_run(out).manifest["shared_copy"] is True
    swapped = tmp_path / "swapped"
    shutil.copytree(runs["team"], swapped)
    left, right = swapped / "team" / "left.zip", swapped / "team" / "right.zip"
    left_bytes = left.read_bytes()
    left.write_bytes(right.read_bytes())
    right.write_bytes(left_bytes)
    with pytest.raises(RunError, match="swapped"):
        share_run(swapped, tmp_path / "copy2")
    assert not (tmp_path / "copy2").exists()


def test_share_run_drops_buffers_and_machine_paths_and_still_evaluates(runs, tmp_path):
    import zipfile

    from sb3_aen.cli import main as cli_main
    from sb3_aen.workflows.share import share_run

    for name in ("td3", "team"):
        src = runs[name]
        (src / "fake_replay_buffer.pkl").write_bytes(b"0" * 1000)  # what an interrupted run leaves next to its zip
        evaluate_run(src)  # writes RUN/evaluation.json, which names this machine's path
        out = share_run(src, tmp_path / name)
        assert not list(out.rglob("*replay_buffer.pkl"))
        assert not list(out.rglob("evaluation.json")) and (out / "evaluations.json").is_file()
        for f in out.rglob("*"):  # no file of the copy names this machine's folders
            if f.is_file() and f.suffix in (".json", ".yml", ".csv"):
                assert str(runs["root"]) not in f.read_text(), f
        config = json.loads((out / "config.json").read_text())
        assert config["hyperparams_file"] == f"sb3_aen/presets/{read_run(src).algo}.yml"
        recorded = json.dumps(config)
        assert str(tmp_path) not in recorded and str(runs["root"]) not in recorded
        for z in out.rglob("*.zip"):
            assert json.loads(zipfile.ZipFile(z).read("data"))["tensorboard_log"] is None
        assert (out / "episodes.csv").read_bytes() == (src / "episodes.csv").read_bytes()
        before, after = evaluate_run(src), evaluate_run(out)
        assert after["final_height"] == before["final_height"] and after["return"] == before["return"]
        (src / "fake_replay_buffer.pkl").unlink()
    assert cli_main(["share", str(runs["td3"]), "--out", str(tmp_path / "td3")]) == 2  # exists: refused
    assert cli_main(["share", str(runs["td3"]), "--out", str(tmp_path / "td3"), "--overwrite"]) == 0
    assert cli_main(["share", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2

"""The one algorithm table (sb3_aen.registry) reaches every consumer: make_team, the workflows, the CLI,
the zoo and export; AEN-SAC is reachable from all of them through its registry line alone."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sb3_aen import AENSAC, AENTD3, presets, registry
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import make_team, resolve_algorithm
from sb3_aen.workflows import config as cfgmod


def test_every_consumer_reads_the_registry():
    names = [spec.name for spec in registry.REGISTRY]
    assert list(cfgmod.ALGOS) == names
    for spec in registry.REGISTRY:
        assert cfgmod.ALGOS[spec.name]["kind"] == spec.kind and cfgmod.ALGOS[spec.name]["label"] == spec.label
        assert cfgmod.model_class(spec.name) is spec.load()
        assert (cfgmod.hyperparams_dir() / spec.preset).is_file(), spec.preset
        assert cfgmod.load_hyperparams(spec.name).source == str(presets.path(spec.preset))
    assert cfgmod.model_class("aen_sac") is AENSAC and cfgmod.model_class("itd3") is AENTD3
    assert resolve_algorithm("AENSAC") == (AENSAC, {})
    assert resolve_algorithm("itd3") == (AENTD3, {"independent": True})
    with pytest.raises(KeyError, match="aen_sac"):
        registry.get("nope")


@pytest.mark.parametrize("env", ["cooperative", "two_arm_lift"])
def test_aen_sac_preset_resolves(env):
    cfg = cfgmod.load_hyperparams("aen_sac", env)
    # learned from 0.01, not SAC's 1.0 (docs/RESULTS.md, "AEN-SAC's entropy coefficient")
    assert cfg.model_kwargs["ent_coef"] == "auto_0.01" and "policy_delay" not in cfg.model_kwargs


def test_make_team_builds_aen_sac_learners_that_train():
    team = make_team(parallel_env(), "AENSAC", seed=0, learning_starts=50, batch_size=32,
                     policy_kwargs={"net_arch": [16, 16]})
    assert all(isinstance(m, AENSAC) and m.has_aen for m in team.models.values())
    team.learn(120)
    assert all(m.num_timesteps == 120 for m in team.models.values())


def test_zoo_registers_aen_sac_as_a_team_facade():
    from sb3_aen.zoo.registration import ZOO_ALGOS, spec_of, zoo_algorithms
    from sb3_aen.zoo.team_facade import AENTeam, team_facade

    algos = zoo_algorithms()
    # every registry entry under its own name, but td3 (rl-zoo3's own name): ours is centralized_td3
    assert ZOO_ALGOS == ("aen_td3", "itd3", "aen_sac", "aen_tqc", "aen_crossq", "centralized_td3") == tuple(algos)
    assert [spec_of(name) for name in ZOO_ALGOS] == list(registry.REGISTRY) and spec_of("td3") is None
    assert issubclass(algos["aen_sac"], AENTeam) and algos["aen_sac"].algorithm == "AENSAC"
    assert algos["aen_sac"] is team_facade("AENSAC") and algos["aen_td3"] is AENTeam


def test_export_knows_an_aen_sac_zip(tmp_path):
    from sb3_aen.export import algorithm_of_zip, export_policy

    team = make_team(parallel_env(), "AENSAC", seed=0, learning_starts=10_000, policy_kwargs={"net_arch": [16, 16]})
    team.learn(40)
    agent, model = next(iter(team.models.items()))
    model.save(tmp_path / "a.zip")
    assert algorithm_of_zip(tmp_path / "a.zip") is AENSAC
    out = export_policy(tmp_path / "a.zip", tmp_path / "exp", name=agent)
    assert (out / f"{agent}.onnx").is_file()
    obs = np.zeros((1, model.observation_space.shape[0]), dtype=np.float32)
    assert np.all(np.abs(model.predict(obs, deterministic=True)[0]) <= model.action_space.high)


def test_aen_sac_trains_on_the_lift_through_the_cli_and_exports(tmp_path):
    """The Done-when path of AEN-SAC on the real task: ``sb3-aen train --algo aen_sac`` on the two-arm lift, then
    ``sb3-aen evaluate`` and ``sb3-aen export`` of that run folder, an ONNX actor per arm that onnxruntime runs."""
    import onnxruntime as ort

    from sb3_aen.cli import main
    from sb3_aen.workflows.runs import read_run

    run = tmp_path / "aen_sac_lift"
    rc = main(["train", "--algo", "aen_sac", "--env", "two_arm_lift", "--timesteps", "60", "--seed", "0",
               "--out", str(run), "--eval-freq", "60", "--set", "learning_starts=20", "batch_size=16",
               "policy_kwargs=dict(net_arch=[16])", "env_kwargs.physics=fast", "env_kwargs.horizon=30"])
    assert rc == 0
    info = read_run(run)
    assert info.algo == "aen_sac" and info.status == "complete" and info.num_timesteps == 60
    assert main(["evaluate", str(run), "--json", str(tmp_path / "eval.json")]) == 0
    assert main(["export", str(run), "--out", str(tmp_path / "exported")]) == 0
    onnx_files = sorted((tmp_path / "exported").rglob("*.onnx"))
    assert {f.stem for f in onnx_files} >= {"left", "right"}, onnx_files
    for f in onnx_files:
        session = ort.InferenceSession(str(f), providers=["CPUExecutionProvider"])
        inp = session.get_inputs()[0]
        action = session.run(None, {inp.name: np.zeros((1, inp.shape[1]), dtype=np.float32)})[0]
        assert action.shape[0] == 1 and np.all(np.abs(action) <= 1.0 + 1e-6)


# -- the algorithms on sb3-contrib (the contrib extra) -------------------------------------------------------
CONTRIB = ("aen_tqc", "aen_crossq")


@pytest.mark.parametrize("algo", CONTRIB)
def test_contrib_algorithm_trains_on_the_lift_through_the_cli_and_exports(tmp_path, algo):
    """``sb3-aen train --algo aen_tqc|aen_crossq`` on the two-arm lift's fast physics, then ``sb3-aen export`` of the
    run folder: an ONNX actor per arm that onnxruntime runs and that matches ``predict`` of the run's zip; then
    ``sb3-aen deploy --sim`` replays that export through the 20 Hz controller."""
    pytest.importorskip("sb3_contrib")
    import onnxruntime as ort

    from sb3_aen.cli import main
    from sb3_aen.export import algorithm_of_zip
    from sb3_aen.workflows.runs import read_run

    cls = registry.get(algo).load()
    run = tmp_path / algo
    rc = main(["train", "--algo", algo, "--env", "two_arm_lift", "--timesteps", "40", "--seed", "0",
               "--out", str(run), "--eval-freq", "40", "--set", "learning_starts=20", "batch_size=16",
               "policy_kwargs=dict(net_arch=[16])", "env_kwargs.physics=fast", "env_kwargs.horizon=20"])  # fmt: skip
    assert rc == 0
    info = read_run(run)
    assert info.algo == algo and info.status == "complete" and info.num_timesteps == 40
    assert main(["export", str(run), "--out", str(tmp_path / "exported")]) == 0
    onnx_files = sorted((tmp_path / "exported").rglob("*.onnx"))
    assert [f.stem for f in onnx_files] == ["left", "right"], onnx_files
    rng = np.random.default_rng(0)
    for f in onnx_files:
        member = run / "team" / f"{f.stem}.zip"
        assert algorithm_of_zip(member) is cls
        model = cls.load(member, device="cpu")
        assert model.has_aen and model.num_timesteps == 40
        session = ort.InferenceSession(str(f), providers=["CPUExecutionProvider"])
        obs = rng.uniform(-1, 1, size=(32, *model.observation_space.shape)).astype(np.float32)
        got = session.run(None, {session.get_inputs()[0].name: obs})[0]
        np.testing.assert_allclose(got, model.predict(obs, deterministic=True)[0], atol=1e-5, rtol=0)
    # and the export drives the standalone 20 Hz controller in the simulator (status 1: it ran, the untrained team
    # did not lift; 2 would be an input error)
    out = tmp_path / "deploy"
    assert main(["deploy", str(tmp_path / "exported"), "--sim", "--policy-steps", "4", "--out", str(out)]) == 1
    (replay,) = json.loads((out / "summary.json").read_text())["runs"]
    assert replay["ticks"] == 20 and replay["end"] == "max_ticks" and not replay["controller_safe_stop"]


@pytest.mark.parametrize("algo", CONTRIB)
def test_contrib_presets_resolve_for_both_envs(algo):
    pytest.importorskip("sb3_contrib")
    for env in ("cooperative", "two_arm_lift"):
        cfg = cfgmod.load_hyperparams(algo, env)
        own = "top_quantiles_to_drop_per_net" if algo == "aen_tqc" else "policy_delay"
        assert cfg.model_kwargs["ent_coef"] == "auto_0.01" and own in cfg.model_kwargs  # aen_sac.yml's
        assert ("tau" in cfg.model_kwargs) == (algo == "aen_tqc")  # CrossQ has no target networks


def test_without_sb3_contrib_the_contrib_algorithms_say_which_extra_to_install(tmp_path, monkeypatch, capsys):
    """``sys.modules[name] = None`` is how Python marks a module as not importable: the real import machinery then
    raises ModuleNotFoundError, as on an install without sb3-contrib. The other algorithms keep working."""
    import sys

    import sb3_aen
    from sb3_aen.cli import main

    for name in [m for m in sys.modules if m == "sb3_contrib" or m.startswith(("sb3_contrib.", "sb3_aen.aen_tqc",
                                                                                  "sb3_aen.aen_crossq"))]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)
    hint = r"pip install 'sb3-aen\[contrib\]'"
    for name, label in (("aen_tqc", "AEN-TQC"), ("aen_crossq", "AEN-CrossQ")):
        with pytest.raises(registry.MissingExtraError, match=rf"^{label} needs sb3_contrib, .*{hint}$"):
            registry.get(name).load()
    with pytest.raises(ImportError, match=hint):
        make_team(parallel_env(), "AENTQC")
    with pytest.raises(ImportError, match=hint):
        resolve_algorithm("TQC")
    with pytest.raises(ImportError, match=hint):
        sb3_aen.AENCrossQ  # noqa: B018
    capsys.readouterr()
    run = tmp_path / "run"
    assert main(["train", "--algo", "aen_crossq", "--env", "cooperative", "--timesteps", "10", "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith("AEN-CrossQ needs sb3_contrib, which is not installed: " + hint.replace("\\", ""))
    assert not run.exists()  # refused before anything is written
    assert resolve_algorithm("AENSAC") == (AENSAC, {})  # the rest of the table does without it
    from sb3_aen.export import ExportError, algorithm_of_zip

    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as zf:  # a checkpoint of a policy export does not know
        zf.writestr("data", '{"policy_class": {"__module__": "stable_baselines3.ppo.policies"}}')
    with pytest.raises(ExportError, match=r"supported: TD3, DDPG, SAC, TQC, AENTD3, AENSAC, AENTQC, AENCrossQ\)"):
        algorithm_of_zip(other)


# -- the presets are package data ----------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]


def test_every_preset_is_a_resource_of_the_package():
    from importlib import resources

    shipped = {entry.name for entry in resources.files("sb3_aen.presets").iterdir()}
    assert {spec.preset for spec in registry.REGISTRY} <= shipped
    assert presets.names() == sorted(name for name in shipped if name.endswith(".yml"))
    assert presets.path("aen_td3") == presets.path("aen_td3.yml") == presets.directory() / "aen_td3.yml"
    with pytest.raises(FileNotFoundError, match=r"no preset nope\.yml .*aen_td3\.yml"):
        presets.path("nope")


def test_the_checkout_keeps_zoo_hyperparams_as_a_link_to_the_presets():
    """Older command lines (``-conf zoo_hyperparams/aen_td3.yml``) and run folders name the old location."""
    old = ROOT / "zoo_hyperparams"
    if not old.is_dir():
        pytest.skip("not a source checkout with symbolic links")
    for name in presets.names():
        assert (old / name).samefile(presets.path(name)), name


def test_a_built_wheel_ships_every_preset(tmp_path):
    """``pip wheel`` of a copy of the project (the checkout stays clean), without build isolation (offline)."""
    setuptools = pytest.importorskip("setuptools")
    if tuple(int(x) for x in setuptools.__version__.split(".")[:2]) < (70, 1):
        pytest.importorskip("wheel")  # bdist_wheel is part of setuptools from 70.1
    src = tmp_path / "src"
    shutil.copytree(ROOT / "sb3_aen", src / "sb3_aen", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("setup.cfg", "pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    out = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(src)],
        check=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    (wheel,) = out.glob("sb3_aen-*.whl")
    files = set(zipfile.ZipFile(wheel).namelist())
    for spec in registry.REGISTRY:
        assert f"sb3_aen/presets/{spec.preset}" in files, spec.preset
    assert {f"sb3_aen/presets/{name}" for name in presets.names()} <= files


def test_star_import_works_with_and_without_sb3_contrib():
    """``from sb3_aen import *`` imports every name in ``__all__``; without sb3-contrib it used to fail on AENTQC.
    Fresh interpreters, since ``__all__`` is decided when sb3_aen is first imported."""
    probe = ("import sys\n{block}from sb3_aen import *\nimport sb3_aen\n"
             "print(sorted(n for n in sb3_aen.__all__ if n.startswith('AEN')), AENTD3.__name__, AENSAC.__name__)\n")
    outs = []
    for block in ("", "sys.modules['sb3_contrib'] = None\n"):
        done = subprocess.run([sys.executable, "-c", probe.format(block=block)], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        outs.append(done.stdout.strip())
    if importlib.util.find_spec("sb3_contrib") is not None:
        assert outs[0].startswith("['AENCrossQ', 'AENCrossQPolicy', 'AENSAC', 'AENSACPolicy', 'AENTD3', 'AENTD3Policy', "
                                  "'AENTQC', 'AENTQCPolicy']")
    assert outs[1] == "['AENSAC', 'AENSACPolicy', 'AENTD3', 'AENTD3Policy'] AENTD3 AENSAC"

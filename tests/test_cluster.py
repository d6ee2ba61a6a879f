"""``sb3-aen seeds --ray`` (issue 17): seeds as tasks on a Ray head this module starts on this machine.

Two seeds of the cooperative env at tiny budgets: the same study locally and on Ray gives the same seeds; a seed
stopped midway (SIGTERM to its Ray worker) is reported, the other goes on, and ``--resume`` on Ray continues it to
the result a local resume of the same checkpoint gives.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import re
import signal
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

# Ray advertises this machine's network address unless told that the cluster is this machine alone (Ray's switch
# for single-machine clusters, read when ray is imported): the test cluster stays on the loopback interface.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import pytest
import torch as th

from sb3_aen.cli import main as cli_main
from sb3_aen.workflows import cluster
from sb3_aen.workflows.runs import read_run
from sb3_aen.workflows.seeds import run_seeds

th.set_num_threads(1)

# 40-step episodes of the bar-lift, 16-unit nets, a few gradient steps: the machinery, not the learning
TINY = ["learning_starts=50", "batch_size=16", "buffer_size=1000", "policy_kwargs=dict(net_arch=[16])"]
COOP = dict(env="cooperative", overrides=TINY)

# one Ray head per test process: under `pytest -n 2 --dist loadgroup` these tests share one worker
pytestmark = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module")
def ray_head():
    """A Ray head with 2 CPUs started here (``address="local"``: never a cluster found on the machine), its
    address, stopped at the end of the module; every test of the module shares it (starting one takes seconds)."""
    import ray

    sigterm = signal.getsignal(signal.SIGTERM)  # ray.init replaces it, and shutdown leaves Ray's in place
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
        signal.signal(signal.SIGTERM, sigterm)


def _episodes(run: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader((run / "episodes.csv").open()))
    for row in rows:
        row.pop("time_s")  # wall clock
    return rows


def _weights(run: Path) -> dict[str, th.Tensor]:
    """Every parameter of the run's checkpoint (``model.zip`` or the team's zips)."""
    out = {}
    for z in sorted([run / "model.zip"] if (run / "model.zip").is_file() else (run / "team").glob("*.zip")):
        params = th.load(io.BytesIO(zipfile.ZipFile(z).read("policy.pth")), map_location="cpu")
        out.update({f"{z.name}/{k}": v for k, v in params.items()})
    return out


def assert_same_seed(a: Path, b: Path) -> None:
    """Two trainings of one seed gave the same run: evaluations, training episodes, weights, config."""
    ra, rb = read_run(a), read_run(b)
    assert ra.status == rb.status == "complete" and ra.num_timesteps == rb.num_timesteps
    assert ra.manifest["final_evaluation"] == rb.manifest["final_evaluation"]
    assert json.loads((a / "evaluations.json").read_text()) == json.loads((b / "evaluations.json").read_text())
    assert _episodes(a) == _episodes(b)
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys() and wa
    for key in wa:
        assert th.equal(wa[key], wb[key]), key
    # the same recorded command line and settings (a Ray worker is told the driver's, as a spawned process is)
    assert json.loads((a / "config.json").read_text()) == json.loads((b / "config.json").read_text())


def _per_seed(summary_file: Path) -> list[dict]:
    rows = json.loads(summary_file.read_text())["runs"]
    return [{k: v for k, v in r.items() if k not in ("run", "wall_s")} for r in rows]


def test_the_same_study_gives_the_same_seeds_locally_and_on_ray(ray_head, tmp_path, capsys):
    study = ["seeds", "--algo", "aen_td3", "--seeds", "0-1", "--env", "cooperative", "--timesteps", "100",
             "--eval-freq", "50", "--set", *TINY]
    assert cli_main([*study, "--jobs", "2", "--out", str(tmp_path / "local")]) == 0
    assert cli_main([*study, "--ray", ray_head, "--out", str(tmp_path / "ray")]) == 0
    out = capsys.readouterr().out
    assert "ray: 2 aen_td3 seeds [0, 1] submitted, 1 CPU each, to a cluster of 2 CPUs" in out
    assert _per_seed(tmp_path / "local" / "seeds_aen_td3.json") == _per_seed(tmp_path / "ray" / "seeds_aen_td3.json")
    for seed in (0, 1):
        assert_same_seed(tmp_path / "local" / f"aen_td3_seed{seed}", tmp_path / "ray" / f"aen_td3_seed{seed}")
    # the run folders hold the same files
    local = sorted(p.relative_to(tmp_path / "local") for p in (tmp_path / "local").rglob("*") if p.is_file())
    remote = sorted(p.relative_to(tmp_path / "ray") for p in (tmp_path / "ray").rglob("*") if p.is_file())
    assert [p for p in local if "events.out" not in p.name] == [p for p in remote if "events.out" not in p.name]


def _pid_writing_into(folder: Path) -> int | None:
    """The process that holds a file of ``folder`` open (a training run keeps its TensorBoard log open)."""
    prefix = str(folder.resolve()) + os.sep
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            if any(os.readlink(fd).startswith(prefix) for fd in (proc / "fd").iterdir()):
                return int(proc.name)
        except OSError:  # gone, or not ours to read
            continue
    return None


def _stop_midway(run: Path, timeout: float = 300.0) -> dict:
    """Once ``run`` has trained one episode, SIGTERM the Ray worker training it (what a job scheduler sends)."""
    what: dict = {}
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if (run / "episodes.csv").is_file() and len((run / "episodes.csv").read_text().splitlines()) > 1:
            pid = _pid_writing_into(run)
            if pid is not None:
                os.kill(pid, signal.SIGTERM)
                what["pid"] = pid
                return what
        time.sleep(0.02)
    return what


def test_a_stopped_seed_resumes_on_ray_as_it_does_locally_and_a_failing_one_leaves_the_others_going(
    ray_head, tmp_path, capsys, monkeypatch
):
    # td3: a resumed single model restarts its env from the run's seed, so a resume is reproducible
    # (a resumed team's first episode starts from an unseeded reset; see docs/cluster.md)
    root = tmp_path / "ray"
    kwargs = dict(timesteps=400, eval_freq=100, verbose=1, **COOP)
    killed: dict = {}
    killer = threading.Thread(target=lambda: killed.update(_stop_midway(root / "td3_seed1")), daemon=True)
    killer.start()
    summary = run_seeds("td3", "0-1", root, ray=ray_head, **kwargs)
    killer.join()
    assert killed.get("pid"), "seed 1 finished before it could be stopped"
    rows = {r["seed"]: r for r in summary["runs"]}
    assert rows[0]["status"] == "complete" and rows[0]["num_timesteps"] == 400  # the other seed went on
    assert rows[1]["status"] == "interrupted" and rows[1]["error"] == "interrupted"
    assert 0 < rows[1]["num_timesteps"] < 400
    assert "seed 1: failed: interrupted" in capsys.readouterr().err
    assert json.loads((root / "seeds_td3.json").read_text())["complete"] == 1

    # the same checkpoint, resumed locally and on Ray; on Ray next to a seed that fails (one Ray call for both:
    # each call starts fresh worker processes)
    shutil.copytree(root / "td3_seed1", tmp_path / "local" / "td3_seed1")
    local = run_seeds("td3", "1", tmp_path / "local", resume=True, **kwargs)
    assert local["complete"] == 1
    stamp = (root / "td3_seed0" / "run.json").stat().st_mtime_ns
    # seed 2: an interrupted run of sb3-aen's (seed 1's checkpoint) whose config was edited to a learning rate the
    # resume refuses: it fails on its worker. (A foreign file in its place is refused up front since issue 40.)
    shutil.copytree(root / "td3_seed1", root / "td3_seed2")
    config = json.loads((root / "td3_seed2" / "config.json").read_text())
    config["hyperparams"]["learning_rate"] = -1.0
    (root / "td3_seed2" / "config.json").write_text(json.dumps(config))
    monkeypatch.setattr(cluster, "PROGRESS_EVERY_S", 0.2)
    again = run_seeds("td3", "0-2", root, resume=True, ray=ray_head, **kwargs)
    rows = {r["seed"]: r for r in again["runs"]}
    assert [rows[s]["status"] for s in (0, 1)] == ["complete", "complete"] and rows[2]["status"] != "complete"
    assert (root / "td3_seed0" / "run.json").stat().st_mtime_ns == stamp  # a finished seed is never rerun
    assert read_run(root / "td3_seed1").manifest["resumed_from"] == summary["runs"][1]["num_timesteps"]
    assert_same_seed(tmp_path / "local" / "td3_seed1", root / "td3_seed1")
    # the failure: its seed, error and traceback on the driver and in the summary; the progress of the others
    captured = capsys.readouterr()
    assert "learning_rate" in rows[2]["error"] and "seed 2: failed: ConfigError:" in captured.err
    assert "Traceback (most recent call last)" in captured.err
    assert "ray: td3: seed 1 " in captured.out
    assert json.loads((root / "seeds_td3.json").read_text())["runs"][2]["error"] == rows[2]["error"]


def test_ctrl_c_on_the_driver_leaves_every_running_seed_resumable(ray_head, tmp_path, monkeypatch, capsys):
    real_wait = cluster._wait

    def ctrl_c_once_both_train(ray, pending, dirs, *args, **kwargs):
        if kwargs.get("deadline") is None:  # the first wait: Ctrl-C once both seeds have trained an episode
            end = time.monotonic() + 300
            while time.monotonic() < end and not all(cluster.steps_done(d) for d in dirs.values()):
                time.sleep(0.02)
            raise KeyboardInterrupt
        return real_wait(ray, pending, dirs, *args, **kwargs)

    monkeypatch.setattr(cluster, "_wait", ctrl_c_once_both_train)
    with pytest.raises(KeyboardInterrupt):
        # a budget neither seed can finish between the Ctrl-C and its stop request reaching it, even on a loaded
        # machine (with 200 steps one seed once completed first); the stop comes after their first episode
        run_seeds("aen_td3", "0-1", tmp_path, timesteps=5000, eval_freq=0, ray=ray_head, **COOP)
    assert "asking 2 aen_td3 seeds to save resumable checkpoints" in capsys.readouterr().err
    summary = json.loads((tmp_path / "seeds_aen_td3.json").read_text())
    # both stopped at a step boundary with a checkpoint --resume takes (the test above resumes one)
    assert [r["status"] for r in summary["runs"]] == ["interrupted", "interrupted"]
    assert all(0 < r["num_timesteps"] < 5000 for r in summary["runs"])


def test_sigterm_on_the_driver_is_taken_as_ctrl_c():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), cluster._sigterm_as_ctrl_c():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this ends
    assert signal.getsignal(signal.SIGTERM) is before


def test_bench_learning_hands_each_seed_to_ray_and_stops_them_on_ctrl_c(ray_head, tmp_path, monkeypatch):
    import ray

    from tests.benchmark_modules import load_benchmark

    bench = load_benchmark("bench_learning")
    calls, cancelled, ctrl_c = [], [], threading.Event()

    def fake_run_seeds(algo, seeds, out_root, **kwargs):  # run_seeds on Ray is the other tests' subject
        assert ray.is_initialized()  # one driver connection for the whole study, opened by the benchmark
        calls.append((algo, seeds[0], kwargs["ray"], kwargs["ray_cpus"]))
        if ctrl_c.is_set():
            raise KeyboardInterrupt
        return {"algo": algo, "runs": [{"seed": seeds[0], "status": "complete"}]}

    monkeypatch.setattr(bench, "run_seeds", fake_run_seeds)
    monkeypatch.setattr(bench, "report", lambda args: None)
    monkeypatch.setattr(cluster, "cancel_all", lambda: cancelled.append(True) or [])
    study = ["--algos", "aen_td3", "td3", "--seeds", "0-1", "--out", str(tmp_path), "--ray", ray_head, "--ray-cpus", "2"]
    bench.main(study)
    assert sorted(calls) == sorted((a, s, ray_head, 2.0) for a in ("aen_td3", "td3") for s in (0, 1))
    assert not cancelled

    ctrl_c.set()
    with pytest.raises(KeyboardInterrupt):
        bench.main(study)
    assert cancelled  # Ctrl-C: the remote seeds are asked to save their checkpoints


def test_without_ray_the_error_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the cluster extra were not installed
    out = tmp_path / "study"
    assert cli_main(["seeds", "--algo", "td3", "--seeds", "0", "--env", "cooperative", "--ray", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--ray needs Ray" in err and 'pip install -e ".[cluster]"' in err
    assert not out.exists()
    assert cli_main(["seeds", "--algo", "td3", "--jobs", "2", "--ray", "--out", str(out)]) == 2  # one or the other
    assert "--jobs is for local processes" in capsys.readouterr().err


def test_the_local_path_does_not_import_ray():
    code = ("import sys; from sb3_aen.cli import build_parser; build_parser(); import sb3_aen.workflows.seeds; "
            "print('ray' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


def test_a_connected_driver_still_refuses_another_address(ray_head):
    """A driver already connected (here: the module's Ray head) used to run the seeds on that cluster whatever
    --ray named; the named address is checked, and one that is not the connected cluster is refused."""
    import socket

    with pytest.raises(cluster.ConfigError, match=r"nosuchhost\.invalid' does not resolve"):
        with cluster.ray_session("nosuchhost.invalid:6379"):
            pass
    with socket.socket() as listening:  # answers, but is not the cluster this driver is connected to
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        other = f"127.0.0.1:{listening.getsockname()[1]}"
        connected_elsewhere = rf"--ray {re.escape(other)}: this process is already connected to the Ray cluster at"
        with pytest.raises(cluster.ConfigError, match=connected_elsewhere):
            with cluster.ray_session(other):
                pass
    for same in (ray_head, None, "auto"):
        with cluster.ray_session(same) as ray:
            assert ray.is_initialized()
    import ray as ray_module

    assert ray_module.is_initialized()  # the session left the module's connection as it found it


def test_an_unreachable_head_is_refused_at_once_in_one_line(tmp_path, capsys):
    """Issue 28 item 11: `seeds --ray nosuchhost:6379` used to hang past 120 s printing Ray's retry lines."""
    import socket

    out = tmp_path / "study"
    start = time.monotonic()
    assert cli_main(["seeds", "--algo", "td3", "--seeds", "0", "--env", "cooperative", "--ray", "nosuchhost.invalid:6379",
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot connect to a Ray cluster: host 'nosuchhost.invalid' does not resolve" in err
    assert not out.exists() and time.monotonic() - start < cluster.CONNECT_TIMEOUT_S + 30  # no minutes of retries
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(cluster.ConfigError, match=rf"127\.0\.0\.1:{port} .*is `ray start --head` running there"):
        cluster.check_reachable(f"127.0.0.1:{port}", timeout=2)
    with pytest.raises(cluster.ConfigError, match="expected HOST:PORT"):
        cluster.check_reachable("head:port")
    with socket.socket() as listening:
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        cluster.check_reachable(f"ray://127.0.0.1:{listening.getsockname()[1]}", timeout=2)  # answers: Ray's turn
    for address in (None, "auto", "local"):
        cluster.check_reachable(address)

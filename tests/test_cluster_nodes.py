"""`seeds --ray` on a two-node cluster (``ray.cluster_utils.Cluster``: two raylets on this machine), issue 28.

The seeds spread over both nodes (one CPU each, both training at once); a node is drained mid-seed (its worker
stops with a checkpoint, as under a scheduler's SIGTERM) and removed; `seeds --resume` then continues that seed on
the remaining node, to the run a local resume of the same checkpoint gives.
"""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import pytest

from sb3_aen.workflows.runs import read_run
from sb3_aen.workflows.seeds import run_seeds
from tests.test_cluster import COOP, _pid_writing_into, assert_same_seed

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]


def _training_at_once(runs, timeout: float = 300.0) -> dict[str, int]:
    """Wait until every run has a worker writing into it; their pids."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        pids = {str(r): _pid_writing_into(r) for r in runs if (r / "episodes.csv").is_file()}
        if len(pids) == len(runs) and all(pids.values()):
            return pids
        time.sleep(0.05)
    return {}


def _ancestors(pid: int) -> set[int]:
    out = set()
    while pid > 1:
        try:
            pid = int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[1])
        except OSError:
            break
        out.add(pid)
    return out


def test_seeds_spread_over_two_nodes_and_a_drained_node_s_seed_resumes_on_the_other(tmp_path):
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    sigterm = signal.getsignal(signal.SIGTERM)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    second = cluster.add_node(num_cpus=1)
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        root = tmp_path / "ray"
        runs = [root / "td3_seed0", root / "td3_seed1"]
        seen: dict = {}

        def drain_the_second_node() -> None:
            pids = _training_at_once(runs)
            seen["pids"] = pids
            for run, pid in pids.items():  # the seed whose worker descends from the second node's raylet
                if second.all_processes["raylet"][0].process.pid in _ancestors(pid):
                    seen["drained"] = run
                    os.kill(pid, signal.SIGTERM)

        drainer = threading.Thread(target=drain_the_second_node, daemon=True)
        drainer.start()
        summary = run_seeds("td3", "0-1", root, timesteps=400, eval_freq=100, verbose=0, ray=True, **COOP)
        drainer.join()
        assert len(seen.get("pids", {})) == 2, "the two seeds did not train at once (one per node)"
        assert seen.get("drained"), "no seed ran on the second node"
        drained = int(seen["drained"][-1])
        rows = {r["seed"]: r for r in summary["runs"]}
        assert rows[1 - drained]["status"] == "complete"
        assert rows[drained]["status"] == "interrupted" and 0 < rows[drained]["num_timesteps"] < 400
        cluster.remove_node(second)  # the node is gone; its seed's checkpoint is on the shared folder

        shutil.copytree(root / f"td3_seed{drained}", tmp_path / "local" / f"td3_seed{drained}")
        local = run_seeds("td3", str(drained), tmp_path / "local", resume=True, timesteps=400, eval_freq=100,
                          verbose=0, **COOP)
        assert local["complete"] == 1
        again = run_seeds("td3", "0-1", root, resume=True, timesteps=400, eval_freq=100, verbose=0, ray=True, **COOP)
        assert again["complete"] == 2
        assert read_run(root / f"td3_seed{drained}").manifest["resumed_from"] == rows[drained]["num_timesteps"]
        assert_same_seed(tmp_path / "local" / f"td3_seed{drained}", root / f"td3_seed{drained}")
    finally:
        ray.shutdown()
        cluster.shutdown()
        signal.signal(signal.SIGTERM, sigterm)

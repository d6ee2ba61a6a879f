"""benchmarks/bench_learning.py end to end on a tiny budget: study, per-seed table, resume."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.benchmark_modules import load_benchmark


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("bench_learning")


# 10-step episodes and tiny nets: the study's machinery, not its learning
TINY = ["env_kwargs.horizon=10", "learning_starts=10", "batch_size=16", "buffer_size=1000",
        "policy_kwargs=dict(net_arch=[16])"]


def test_study_writes_both_tables_and_never_reruns_a_finished_seed(bench, tmp_path, capsys):
    args = ["--algos", "aen_td3", "td3", "--seeds", "0", "--jobs", "2", "--timesteps", "50", "--eval-freq", "25",
            "--out", str(tmp_path), "--set", *TINY[:2], "--set", *TINY[2:]]
    bench.main(args)
    # two --set lists add up (a wrapper script's --set and its caller's: the second used to replace the first)
    config = (tmp_path / "aen_td3" / "aen_td3_seed0" / "config.yml").read_text()
    assert "horizon: 10" in config and "batch_size: 16" in config
    data = json.loads((tmp_path / "learning_table.json").read_text())
    by_algo = {row["algo"]: row for row in data["algorithms"]}
    assert by_algo["aen_td3"]["trained"] == 1 and by_algo["td3"]["complete"] == 1
    seeds = {row["algo"]: row for row in data["seeds"]}
    assert seeds["aen_td3"]["steps"] == 50 and seeds["aen_td3"]["status"] == "complete"
    # evaluations at 25 and 50 steps: the second half (after 25) holds one, and a 50-step policy does not lift
    assert (seeds["td3"]["late_evals"], seeds["td3"]["late_lifts"]) == (1, 0) and by_algo["td3"]["late_evals"] == 1
    # the AEN's error against the true partner action (TensorBoard logs it every 4th episode), / 0.04 rad/s
    assert 0.0 < seeds["aen_td3"]["aen_error"] < 2.0 and seeds["td3"]["aen_error"] is None
    text = (tmp_path / "learning_table.md").read_text()
    assert "Per seed:" in text and re.search(r"\| AEN-TD3 \| 0 \| complete \| 50 \| \d+ \| ", text)  # + wall minutes
    assert (tmp_path / "learning_curves.png").stat().st_size > 0

    # a seed still training is left out of the figure while its algorithm has complete seeds (it would cut the
    # mean curve at its own length), and shown while none is complete
    running = tmp_path / "aen_td3" / "aen_td3_seed1"
    shutil.copytree(tmp_path / "aen_td3" / "aen_td3_seed0", running)
    manifest = json.loads((running / "run.json").read_text())
    (running / "run.json").write_text(json.dumps(dict(manifest, status="running")))
    shown = bench.figure_runs(tmp_path, ["aen_td3", "td3"], [0, 1], "")
    assert sorted((run.algo, run.status) for run in shown) == [("aen_td3", "complete"), ("td3", "complete")]
    assert [run.status for run in bench.figure_runs(tmp_path, ["aen_td3"], [1], "")] == ["running"]
    shutil.rmtree(running)

    stamp = (tmp_path / "aen_td3" / "aen_td3_seed0" / "run.json").stat().st_mtime_ns
    bench.main([*args, "--resume"])
    assert (tmp_path / "aen_td3" / "aen_td3_seed0" / "run.json").stat().st_mtime_ns == stamp
    with pytest.raises(Exception, match="already exists"):
        bench.main(args)  # without --resume a finished study is not overwritten


def test_the_study_takes_every_registry_algorithm(bench, tmp_path):
    """Issue 29's rows (AEN-TQC, AEN-CrossQ beside AEN-SAC) come out of the same study machinery, with the AEN's
    error column for each algorithm that has an AEN."""
    bench.main(["--algos", "aen_tqc", "aen_crossq", "--seeds", "0", "--jobs", "1", "--timesteps", "50", "--eval-freq",
                "25", "--out", str(tmp_path), "--set", *TINY])
    data = json.loads((tmp_path / "learning_table.json").read_text())
    seeds = {row["algo"]: row for row in data["seeds"]}
    assert {a: (r["status"], r["steps"]) for a, r in seeds.items()} == {"aen_tqc": ("complete", 50),
                                                                        "aen_crossq": ("complete", 50)}
    assert all(r["aen_error"] is not None and r["aen_error"] >= 0.0 for r in seeds.values())
    text = (tmp_path / "learning_table.md").read_text()
    assert "| AEN-TQC | 0 | complete | 50 |" in text and "| AEN-CrossQ | 0 | complete | 50 |" in text
    assert bench.WITH_AEN >= {"aen_td3", "aen_sac", "aen_tqc", "aen_crossq"} and not bench.WITH_AEN & {"itd3", "td3"}


def test_the_tables_rebuild_from_the_committed_record_without_the_weights(bench, tmp_path):
    """collect_study_logs.sh copies runs without their weights; the report rebuilt from that record gives the same
    rows (judgements and AEN errors are kept next to the logs), and --runs-only leaves the record's tables alone."""
    study, record = tmp_path / "study", tmp_path / "record"
    bench.main(["--algos", "aen_td3", "td3", "--seeds", "0", "--jobs", "1", "--timesteps", "50", "--eval-freq", "25",
                "--out", str(study), "--set", *TINY])
    record.mkdir()
    (record / "learning_table.md").write_text("the record's own table\n")
    collect = Path(__file__).resolve().parents[1] / "benchmarks" / "collect_study_logs.sh"
    subprocess.run(["bash", str(collect), str(study), str(record), "--runs-only"], check=True)
    assert (record / "learning_table.md").read_text() == "the record's own table\n"
    assert not list(record.rglob("*.zip")) and not list(record.rglob("tb"))
    assert (record / "aen_td3" / "aen_td3_seed0" / "aen_error.json").is_file()

    def rows(out):
        return {r["algo"]: {k: v for k, v in r.items() if k not in ("run", "weights_kept")}
                for r in json.loads((out / "learning_table.json").read_text())["seeds"]}

    bench.main(["--report", "--algos", "aen_td3", "td3", "--seeds", "0", "--out", str(record)])
    assert rows(record) == rows(study) and rows(record)["aen_td3"]["status"] == "complete"
    assert rows(record)["aen_td3"]["aen_error"] is not None
    # a judge the record never ran cannot be answered without the weights: the run is not counted as complete
    bench.main(["--report", "--algos", "td3", "--seeds", "0", "--out", str(record), "--judge-starts", "2"])
    assert rows(record)["td3"]["status"] == "broken"
    with pytest.raises(subprocess.CalledProcessError):
        subprocess.run(["bash", str(collect), str(study), str(record), "--tables"], check=True, capture_output=True)


def test_finetune_report_gives_the_violation_rate_per_delta(bench, tmp_path):
    from sb3_aen.workflows.training import finetune_run, train_run

    small = {"learning_starts": 10, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}}
    base = train_run("aen_td3", 0, 40, tmp_path / "base", env_kwargs={"horizon": 10}, model_kwargs=small, eval_freq=20)
    tuned = finetune_run(base, deltas=(0.015, 0.01), timesteps=30, refill_steps=10, eval_freq=15,
                         force_limits=(30.0, 20.0))
    bench.main(["--finetune", str(base), str(tuned)])
    rows = bench.violation_rates(base, tuned)
    assert [(r["run"], r["delta"]) for r in rows] == [
        ("before (base run)", 0.02), ("after fine-tuning", 0.015), ("after fine-tuning", 0.01)]
    for r in rows:
        assert r["episodes"] >= 1 and 0.0 <= r["violation_rate"] <= 1.0
    assert rows[0]["steps"] == 40 and rows[-1]["steps"] == 100
    assert rows[-1]["eval_safety_stop"] is not None  # the stage ends with a noise-free evaluation at 0.01
    assert [r["force_limit"] for r in rows] == [None, 30.0, 20.0]
    for r in rows:
        assert 0.0 <= r["force_stop_rate"] <= 1.0 and r["max_peak_handle_force"] >= r["peak_handle_force"]
    assert rows[-1]["eval_force_stop"] is not None
    assert "| after fine-tuning | 0.01 | 20 |" in (tuned / "violation_rates.md").read_text()


def test_compare_draws_settings_side_by_side(bench, tmp_path):
    from sb3_aen.workflows.training import train_run

    small = {"learning_starts": 10, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}}
    a = train_run("td3", 0, 40, tmp_path / "a", env_kwargs={"horizon": 10}, model_kwargs=small, eval_freq=20)
    figure = tmp_path / "variants.png"
    bench.main(["--compare", f"paper={a}", f"again={a}", "--figure", str(figure)])
    assert figure.stat().st_size > 10_000
    with pytest.raises(SystemExit):
        bench.main(["--compare", str(a)])  # no LABEL=

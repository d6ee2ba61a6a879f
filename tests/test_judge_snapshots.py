"""benchmarks/judge_snapshots.py: a study's snapshots judged like its final checkpoints, cached, summarized."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from tests.benchmark_modules import ROOT, load_benchmark

# 10-step episodes and tiny nets: the study's machinery, not its learning (as in test_bench_learning); trained on
# the reference physics from the nominal start (the presets train on the fast physics from perturbed starts), so
# that the judge's physics is the run's own
TINY = ["env_kwargs.horizon=10", "learning_starts=10", "batch_size=16", "buffer_size=1000",
        "policy_kwargs=dict(net_arch=[16])", "env_kwargs.physics=reference", "env_kwargs.init_noise=0"]


@pytest.fixture(scope="module")
def judge_snapshots():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # the script imports bench_learning as its neighbour
    try:
        yield load_benchmark("judge_snapshots")
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def test_every_snapshot_and_the_final_checkpoint_are_judged_once(judge_snapshots, tmp_path, capsys):
    bench = load_benchmark("bench_learning")
    bench.main(["--algos", "td3", "--seeds", "0", "--jobs", "1", "--timesteps", "50", "--eval-freq", "25",
                "--snapshot-freq", "25", "--out", str(tmp_path), "--set", *TINY])
    capsys.readouterr()
    # --budgets: only the checkpoints at those step counts (the snapshot at 25 is left for the next call)
    judge_snapshots.main(["--out", str(tmp_path), "--algos", "td3", "--seeds", "0", "--starts", "2", "--budgets", "50"])
    assert "at 25 steps" not in capsys.readouterr().out
    assert list(json.loads((tmp_path / "sample_efficiency.json").read_text())["cells"]["td3"]["0"]) == ["50"]
    judge_snapshots.main(["--out", str(tmp_path), "--algos", "td3", "--seeds", "0", "--starts", "2"])
    printed = capsys.readouterr().out
    assert "td3 seed 0 at 25 steps: no (nominal)" in printed
    # the final checkpoint's evaluation is the one the study's own report made (cached): not judged again
    assert "at 50 steps" not in printed
    data = json.loads((tmp_path / "sample_efficiency.json").read_text())
    cells = data["cells"]["td3"]["0"]
    assert sorted(cells, key=int) == ["25", "50"]  # the snapshot at 25; at 50 the final checkpoint
    # a 50-step policy does not lift: its starts are not judged (it cannot hold the lift), nothing was spent on them
    assert all(not c["lifts"] and c["starts_lifted"] is None and not c["holds"] for c in cells.values())
    run_dir = tmp_path / "td3" / "td3_seed0"
    assert (run_dir / "snapshots" / "25" / "evaluation.json").is_file()  # the run's own physics: evaluate's name
    assert not list(run_dir.rglob("evaluation_*starts*.json"))
    text = (tmp_path / "sample_efficiency.md").read_text()
    assert "| TD3 (centralized) | seeds holding the lift | 0 of 1 | 0 of 1 |" in text
    assert "8 seeds holding the lift **not reached** (no seed holds the lift at any budget)" in text
    assert "| TD3 (centralized) | 0 | no | no |" in text
    assert (tmp_path / "sample_efficiency.png").stat().st_size > 0

    judge_snapshots.main(["--out", str(tmp_path), "--algos", "td3", "--seeds", "0", "--starts", "2"])
    assert "steps: no" not in capsys.readouterr().out  # all cached: nothing judged again


def test_a_lifting_checkpoint_is_judged_on_the_starts(judge_snapshots, tmp_path, capsys):
    """The shipped TD3 team lifts at the nominal start: its perturbed starts are judged on the reference physics."""
    run_dir = tmp_path / "td3" / "td3_seed0"
    shutil.copytree(ROOT / "checkpoints" / "td3", run_dir, ignore=shutil.ignore_patterns("tb", "evaluation*.json"))
    judge_snapshots.main(["--out", str(tmp_path), "--algos", "td3", "--seeds", "0", "--starts", "2",
                          "--hold", "0.5", "--need", "1"])
    capsys.readouterr()
    (cell,) = json.loads((tmp_path / "sample_efficiency.json").read_text())["cells"]["td3"]["0"].values()
    assert cell["lifts"] and cell["final_height"] > 1.3 and cell["starts_lifted"] in (0, 1, 2)
    assert cell["holds"] == (cell["starts_lifted"] >= 1)
    # cached under evaluate's name (the shipped TD3 trained on the fast physics: ..._reference_starts2.json)
    from sb3_aen.workflows.evaluation import evaluation_filename
    from sb3_aen.workflows.runs import read_run

    assert (run_dir / evaluation_filename(read_run(run_dir), "mujoco", physics="reference", starts=2)).is_file()
    text = (tmp_path / "sample_efficiency.md").read_text()
    assert ("first at **" in text) == cell["holds"]


def test_smallest_budget_needs_that_many_seeds_at_one_budget(judge_snapshots):
    def cell(holds: bool) -> dict:
        return dict(lifts=holds, holds=holds, starts_lifted=20 if holds else None, starts=20)

    cells = {0: {10: cell(True), 20: cell(False), 30: cell(True)}, 1: {10: cell(False), 20: cell(True), 30: cell(True)}}
    rows = judge_snapshots.per_budget(cells, [10, 20, 30])
    assert [r["holding"] for r in rows] == [1, 1, 2]
    assert judge_snapshots.smallest_budget(rows, 2) == 30 and judge_snapshots.smallest_budget(rows, 3) is None
    text = judge_snapshots.format_report({"aen_td3": cells}, 2, "reference", 20, "cmd")
    assert "- AEN-TD3: 2 seeds holding the lift first at **30 steps**." in text
    assert "| AEN-TD3 | 0 | **20/20** | no | **20/20** |" in text
    text = judge_snapshots.format_report({"aen_td3": cells}, 3, "reference", 20, "cmd")
    assert "**not reached** (at most 2 of 2, first at 30 steps)" in text


@pytest.mark.parametrize("bad, message", [(["--starts", "-1"], "--starts"), (["--hold", "0"], "--hold"),
                                          (["--budgets", "0"], "--budgets")])
def test_bad_input_is_refused(judge_snapshots, tmp_path, capsys, bad, message):
    with pytest.raises(SystemExit):
        judge_snapshots.main(["--out", str(tmp_path), *bad])
    assert message in capsys.readouterr().err


def test_an_empty_study_folder_says_so(judge_snapshots, tmp_path, capsys):
    with pytest.raises(SystemExit):
        judge_snapshots.main(["--out", str(tmp_path)])
    assert "no checkpoints" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        judge_snapshots.main(["--out", str(Path(tmp_path) / "missing")])
    assert "no study folder" in capsys.readouterr().err

"""Issue 36's benchmarks: the fresh judge (benchmarks/fresh_judge.py) and the cost/benefit of --eval-starts
(benchmarks/eval_starts_choice.py), on a tiny lift run (10-step episodes: the machinery, not the learning)."""

from __future__ import annotations

import json
import sys

import pytest

from sb3_aen.workflows.training import train_run
from tests.benchmark_modules import ROOT, load_benchmark

LIFT = dict(
    env_kwargs={"horizon": 10},
    model_kwargs={"learning_starts": 10, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}},
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("holding")
    return train_run("td3", 0, 30, root / "td3", eval_freq=0, eval_starts=0, snapshot_freq=0, **LIFT)


@pytest.fixture(scope="module")
def fresh_judge():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # it imports probe_robustness as its neighbour
    try:
        yield load_benchmark("fresh_judge")
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def test_the_fresh_judge_judges_starts_20_on_and_its_conditions_and_caches_the_verdict(fresh_judge, tiny_run, tmp_path):
    out = tmp_path / "fresh.md"
    argv = [str(tiny_run), "--starts", "3", "--hold", "2", "--conditions", "delay1", "--out", str(out)]
    assert fresh_judge.main(argv) == 0
    record = json.loads((tiny_run / fresh_judge.RECORD).read_text())
    assert record["settings"] == {"physics": "reference", "first": 20, "starts": 3, "hold": 2,
                                  "conditions": ["delay1"], "early_exit": False}
    assert record["starts_judged"] == 3 and 0 <= record["starts_lifted"] <= 3 and "delay1" in record["conditions"]
    assert record["holds"] == (record["nominal"] and record["starts_lifted"] >= 2 and record["conditions"]["delay1"])
    assert f"`{record['checkpoint']}`" in out.read_text()
    assert json.loads(out.with_suffix(".json").read_text())["records"] == [record]
    # the same settings read the cache (the record is not rewritten); other settings judge again
    stamp = (tiny_run / fresh_judge.RECORD).stat().st_mtime_ns
    fresh_judge.main(argv)
    assert (tiny_run / fresh_judge.RECORD).stat().st_mtime_ns == stamp
    fresh_judge.main([str(tiny_run), "--starts", "3", "--hold", "3", "--conditions", "delay1", "--early-exit"])
    again = json.loads((tiny_run / fresh_judge.RECORD).read_text())
    assert again["settings"]["hold"] == 3 and again["settings"]["early_exit"]
    if not again["nominal"]:  # a 30-step policy rarely lifts: early exit stops at the nominal start
        assert again["starts_judged"] == 0 and again["conditions"] == {} and not again["holds"]


def test_the_fresh_judge_caches_an_online_actor_verdict_apart(fresh_judge, tiny_run):
    argv = [str(tiny_run), "--starts", "1", "--hold", "1", "--conditions", "delay1", "--early-exit"]
    fresh_judge.main([*argv, "--actor", "online"])
    online = json.loads((tiny_run / "judge_fresh_online.json").read_text())
    assert online["settings"]["actor"] == "online"
    fresh_judge.main(argv)
    assert "actor" not in json.loads((tiny_run / fresh_judge.RECORD).read_text())["settings"]


def test_the_fresh_judge_refuses_a_hold_above_its_starts(fresh_judge, tiny_run):
    with pytest.raises(SystemExit):
        fresh_judge.main([str(tiny_run), "--starts", "3", "--hold", "4"])


def test_eval_starts_choice_picks_best_so_far_by_each_rule():
    bench = load_benchmark("eval_starts_choice")
    cells = {  # one seed: 10k lifts nominal (high return) but holds few starts; 20k holds them
        10000: {"success": 1.0, "return": 200.0, "starts_lifted_each": [True, False, False], "holds": False,
                "episode_s": [1.0, 1.0, 1.0, 1.0]},
        20000: {"success": 1.0, "return": 150.0, "starts_lifted_each": [True, True, True], "holds": True,
                "episode_s": [1.0, 1.0, 1.0, 1.0]},
        30000: {"success": 1.0, "return": 210.0, "starts_lifted_each": [False, True, False], "holds": False,
                "episode_s": [1.0, 1.0, 1.0, 1.0]},
    }
    assert [bench.best_so_far(cells, b, 0) for b in (10000, 20000, 30000)] == [10000, 10000, 30000]
    assert [bench.best_so_far(cells, b, 3) for b in (10000, 20000, 30000)] == [10000, 20000, 20000]
    assert bench.best_so_far(cells, 30000, 1) == 10000  # one start: 10k and 20k tie, the earlier is kept
    text, data = bench.report({"0": cells}, [0, 3], [10000, 20000, 30000], train_rate=20.0, eval_freqs=[2000],
                              command="python benchmarks/eval_starts_choice.py")
    by_rule = {r["rule"]: r for r in data["rules"]}
    assert [by_rule["nominal"]["holding"][b]["holds"] for b in (10000, 20000, 30000)] == [0, 0, 0]
    assert [by_rule["starts 3"]["holding"][b]["holds"] for b in (10000, 20000, 30000)] == [0, 1, 1]
    assert by_rule["starts 3"]["eval_share"][2000] > by_rule["nominal"]["eval_share"][2000] > 0
    assert "| starts 3 | 0 of 1 | 1 of 1 | 1 of 1 |" in text


def test_eval_starts_choice_evaluates_a_checkpoint_as_a_run_would(tiny_run):
    bench = load_benchmark("eval_starts_choice")
    cell = bench.evaluate_cell(tiny_run, 2)
    assert len(cell["starts_lifted_each"]) == 2 and len(cell["episode_s"]) == 3
    assert cell["holds"] is None  # never judged on the reference starts


def test_the_steadiness_screen_counts_held_snapshots_from_its_first_budget(tmp_path):
    screen = load_benchmark("steadiness_screen")
    runs = tmp_path / "study" / "aen_td3_localema" / "aen_td3_seed0" / "snapshots"
    verdicts = {10000: (True, 50, True), 20000: (True, 50, True), 25000: (True, 40, False), 30000: (False, 0, False)}
    for steps, (nominal, lifted, holds) in verdicts.items():
        (runs / str(steps)).mkdir(parents=True)
        record = {"nominal": nominal, "starts_lifted": lifted, "starts_judged": 50, "holds": holds}
        (runs / str(steps) / "judge_fresh_online.json").write_text(json.dumps(record))
    (runs / "35000").mkdir()  # not judged yet
    out = tmp_path / "screen.md"
    assert screen.main(["--study", str(tmp_path / "study"), "--seeds", "0", "--variants", "base=localema:online",
                        "ema=localema", "--out", str(out)]) == 0
    result = json.loads(out.with_suffix(".json").read_text())
    base, ema = result["summary"]
    assert (base["judged"], base["holding"], base["share"]) == (3, 1, 1 / 3)  # 20k, 25k, 30k; 10k is before --from
    assert (ema["judged"], ema["holding"]) == (0, 0)  # no average-actor verdicts cached
    assert "| base | 0 | **50/50** | 40/50 | no | - |" in out.read_text()
    with pytest.raises(SystemExit):
        screen.main(["--study", str(tmp_path), "--variants", "base=localema:target"])


def test_the_steadiness_screen_judges_the_best_so_far_by_the_callbacks_rule(tmp_path):
    """best/ at a budget: the evaluation with the most starts held, then the nominal lift, then the return (ties keep
    the earlier), judged by that snapshot's verdict; the online actor's rows come from the cached evaluations."""
    screen = load_benchmark("steadiness_screen")
    run = tmp_path / "study" / "aen_td3_localema" / "aen_td3_seed0"
    evaluations = [  # (steps, nominal success, return, starts lifted of 5)
        (15000, 1.0, 200.0, 5), (20000, 1.0, 250.0, 4), (25000, 1.0, 190.0, 5), (30000, 1.0, 260.0, 5)]
    verdicts = {15000: True, 20000: True, 25000: False, 30000: True}
    for steps, holds in verdicts.items():
        folder = run / "snapshots" / str(steps)
        folder.mkdir(parents=True)
        for name in ("judge_fresh.json", "judge_fresh_online.json"):
            record = {"nominal": True, "starts_lifted": 50 if holds else 40, "starts_judged": 50, "holds": holds}
            (folder / name).write_text(json.dumps(record))
    rows = [{"timesteps": t, "success": s, "return": r, "starts": 5, "starts_lifted": k} for t, s, r, k in evaluations]
    (run / "evaluations.json").write_text(json.dumps({"evaluations": rows}))
    # the online actor's evaluations: it lifted every start at 25k with the highest return
    for t, s, r, k in evaluations:
        online = {"timesteps": t, "success": s, "return": r + (100 if t == 25000 else 0), "starts": 5, "starts_lifted": k}
        (run / "snapshots" / str(t) / screen.ONLINE_EVALUATION).write_text(json.dumps(online))
    out = tmp_path / "screen.md"
    assert screen.main(["--study", str(tmp_path / "study"), "--seeds", "0", "--variants", "ema=localema",
                        "base=localema:online", "--out", str(out)]) == 0
    result = json.loads(out.with_suffix(".json").read_text())
    ema, base = result["rows"]
    # average actor: 20k holds 4 starts, so best/ stays at 15k; at 25k the tie on starts goes to the earlier (15k);
    # at 30k the return decides (260 > 200)
    assert {b: e["best_steps"] for b, e in ema["best_so_far"].items()} == {"20000": 15000, "25000": 15000, "30000": 30000}
    assert {b: e["best_steps"] for b, e in base["best_so_far"].items()} == {"20000": 15000, "25000": 25000, "30000": 25000}
    assert base["best_so_far"]["30000"]["verdict"]["holds"] is False  # the online run's best/ at 30k drops the lift
    text = out.read_text()
    assert "| ema best/ | 0 | **50/50** (15k) | **50/50** (15k) | **50/50** |" in text
    assert "| base best/ | 0 | **50/50** (15k) | 40/50 | 40/50 (25k) |" in text


def test_the_unlearning_profile_reads_every_snapshot_on_the_reference_episode(tmp_path):
    profile = load_benchmark("unlearning_profile")
    seed5 = ROOT / "docs" / "results" / "study_local" / "teams" / "aen_td3_local_seed5"
    out = tmp_path / "profile.md"
    assert profile.main([str(seed5), "--reference", "20000", "--steps", "10000", "20000", "--out", str(out)]) == 0
    result = json.loads(out.with_suffix(".json").read_text())
    assert result["episode_steps"] == 200 and [r["steps"] for r in result["rows"]] == [10000, 20000]
    ref = result["rows"][1]["agents"]["left"]
    assert ref["actor_rms"] < 1e-5 and abs(ref["q_ref"] - ref["q_own"]) < 1e-3  # the reference on its own episode
    assert result["rows"][0]["agents"]["left"]["actor_rms"] > 0.0 and result["rows"][1]["lifts"]
    with pytest.raises(SystemExit, match="no snapshot at 15000"):
        profile.main([str(seed5), "--reference", "15000"])

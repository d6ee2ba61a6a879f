"""benchmarks/bench_algorithm_step.py: every team algorithm's gradient step timed on a real lift team, tiny budget."""

from __future__ import annotations

import pytest

from tests.benchmark_modules import load_benchmark

bench = load_benchmark("bench_algorithm_step")


def test_the_table_times_a_real_lift_team(capsys):
    algos = ["aen_td3", "itd3"] + (["aen_crossq"] if bench.importlib.util.find_spec("sb3_contrib") else [])
    bench.main(["--algos", *algos, "--steps", "2", "--repeats", "2", "--fill", "260"])
    rows = {line.split("|")[1].strip(): line.split("|") for line in capsys.readouterr().out.splitlines()
            if line.startswith("| ") and not line.startswith("| algorithm")}
    assert set(rows) == {"AEN-TD3", "ITD3"} | ({"AEN-CrossQ"} if len(algos) == 3 else set())
    assert rows["AEN-TD3"][5].strip() == "1.00"
    for cells in rows.values():
        team, per_agent = float(cells[2]), float(cells[4])
        assert team > 0 and per_agent == pytest.approx(team / 2, abs=0.06)


def test_a_fill_below_the_batch_is_refused():
    with pytest.raises(SystemExit, match="fewer transitions than its batch"):
        bench.main(["--algos", "itd3", "--steps", "1", "--repeats", "1", "--fill", "100"])


@pytest.mark.skipif(not bench.importlib.util.find_spec("sb3_contrib"), reason="AEN-CrossQ needs sb3-contrib")
def test_the_compiled_table_times_each_twin_and_says_where_there_is_none(capsys):
    from sb3_aen.common.compiled_update import compiler_problem

    algos = ["aen_crossq"] + (["itd3"] if compiler_problem() is None else [])
    bench.main(["--algos", *algos, "--steps", "2", "--repeats", "1", "--fill", "260", "--compiled", "--check-steps", "2"])
    out = capsys.readouterr().out
    compiled_rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
                     for line in out.split("compiled / eager")[1].splitlines() if line.startswith("| ")}
    assert compiled_rows["AEN-CrossQ"][1:] == ["-"] * 4  # no compiled step: said, not timed
    if "itd3" in algos:
        eager, fast, ratio, _compile_s, diff = compiled_rows["ITD3"]
        assert float(fast) > 0 and float(ratio) == pytest.approx(float(fast) / float(eager), abs=0.02)
        assert float(diff) < 1e-4  # the twin trained the eager team's steps from the same random state

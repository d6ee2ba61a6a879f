"""benchmarks/bench_cooperative_env.py: the table it prints and the arguments it refuses (no timing asserted)."""

from __future__ import annotations

import pytest

from tests.benchmark_modules import load_benchmark

bench = load_benchmark("bench_cooperative_env")


def test_prints_one_row_per_agent_count(capsys):
    assert bench.main(["--steps", "300", "--resets", "20", "--agents", "2", "3"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [row.split("|")[1].strip() for row in rows] == ["2", "3"]
    assert "target >= 3,000 steps/s" in out


def test_measure_counts_episodes():
    row = bench.measure(2, steps=500, resets=5)
    assert row["episodes"] >= 1 and row["steps"] == 500  # horizon 40: every episode ends and is reset
    assert row["steps_per_s_cpu"] > 0 and row["reset_us"] > 0


@pytest.mark.parametrize("argv", [["--steps", "0"], ["--resets", "0"], ["--agents", "1"]])
def test_refuses_bad_arguments(argv):
    with pytest.raises(SystemExit):
        bench.main(argv)

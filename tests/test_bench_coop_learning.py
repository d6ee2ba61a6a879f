"""benchmarks/bench_coop_learning.py: the table it prints and the arguments it refuses up front."""

from __future__ import annotations

import pytest

from tests.benchmark_modules import load_benchmark

bench = load_benchmark("bench_coop_learning")


def test_prints_one_row_per_method_with_each_checkpoint(capsys):
    bench.main(["--methods", "AEN-TD3", "ITD3", "--steps", "600", "--eval-every", "300", "--seeds", "0",
                "--eval-episodes", "2", "--set", "learning_starts=200"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and not line.startswith("| method")]
    assert [row.split("|")[1].strip() for row in rows] == ["AEN-TD3 (learning_starts=200)", "ITD3 (learning_starts=200)"]
    assert "return @300 | return @600" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--methods", "AEN-CrossQ", "--set", "tau=0.05"], "takes no tau"),
        (["--steps", "500", "--eval-every", "1000"], "at least --eval-every"),
        (["--agents", "1"], "at least 2 agents"),
        (["--eval-episodes", "0"], "at least 1"),
        (["--set", "learning_rate"], "KEY=VALUE"),
    ],
)
def test_refuses_bad_arguments_before_training(argv, message, capsys):
    with pytest.raises(SystemExit):
        bench.main(argv)
    assert message in capsys.readouterr().err

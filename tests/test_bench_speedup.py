"""benchmarks/bench_speedup.py: the side-by-side driver runs a tree against itself and refuses bad input."""

from __future__ import annotations

import json

import pytest

from tests.benchmark_modules import ROOT, load_benchmark

bench = load_benchmark("bench_speedup")


def test_a_tree_against_itself_gives_both_tables(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert bench.main(["--baseline", str(ROOT), "--rounds", "1", "--steps", "2", "--repeats", "1",
                       "--learning-steps", "0", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for label in ("SB3 TD3", "sb3_aen.TD3", "AEN-TD3", "ITD3", "AEN-SAC"):
        assert f"| {label} |" in text
    record = json.loads(out.read_text())
    assert set(record["medians"]) == {"baseline", "this"}
    assert all(record["medians"]["this"][f"{name}_ms"] > 0 for name in bench.LEARNERS)


def test_refuses_a_folder_that_is_not_a_checkout(tmp_path):
    with pytest.raises(SystemExit, match="not an sb3-aen checkout"):
        bench.main(["--baseline", str(tmp_path), "--rounds", "1"])


@pytest.mark.parametrize("argv", [[], ["--baseline", ".", "--rounds", "0"], ["--baseline", ".", "--learning-steps", "-1"]])
def test_refuses_bad_arguments(argv):
    with pytest.raises(SystemExit) as info:
        bench.main(argv)
    assert info.value.code == 2

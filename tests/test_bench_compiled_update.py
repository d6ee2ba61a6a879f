"""benchmarks/bench_compiled_update.py: the driver's three tables on a tiny budget, and its refusals.

``torch.compile`` itself is left out here (tests/test_compiled_update.py compiles once): the driver runs with the
compiled program swapped for the same pure step run eagerly, so every path of the script is exercised in seconds.
"""

from __future__ import annotations

import pytest

from sb3_aen.common import compiled_update
from tests.benchmark_modules import load_benchmark

bench = load_benchmark("bench_compiled_update")


@pytest.fixture
def eager_program(monkeypatch):
    monkeypatch.setattr(compiled_update, "_compiled", lambda step=None: step or compiled_update._apply)
    monkeypatch.setattr(bench, "compile_program", lambda fn: fn)


def test_the_three_tables(eager_program, capsys):
    bench.main(["--learners", "aen_td3", "itd3", "--steps", "2", "--repeats", "1", "--check-steps", "4",
                "--rounds", "1", "--learning-steps", "3", "--study-seeds", "0", "--study-steps", "320", "--fused-team"])
    text = capsys.readouterr().out
    assert "| AEN-TD3 | " in text and "| ITD3 | " in text and "| sb3_aen.TD3 |" not in text
    assert "team loop, fast physics" in text and "median of 1 rounds" in text
    (fused,) = [line for line in text.splitlines() if line.startswith("| lift sizes | ")]
    assert float(fused.split("|")[6].split()[0]) < 1e-5  # the vmapped step is both agents' eager steps
    (seed_row,) = [line for line in text.splitlines() if line.startswith("| 0 | ")]
    assert len(seed_row.split("|")) == 7  # seed, eager, compiled, fused control, weight difference
    # the pure step run eagerly is the eager train: the weight check of the step table says so
    for line in text.splitlines():
        if line.startswith(("| AEN-TD3 | ", "| ITD3 | ")):
            assert float(line.split("|")[6].split()[0]) < 1e-6


@pytest.mark.parametrize("argv", [["--check-steps", "1"], ["--rounds", "-1"], ["--study-steps", "0"],
                                  ["--learners", "sac"]])
def test_bad_arguments_are_refused(argv):
    with pytest.raises(SystemExit) as info:
        bench.main(argv)
    assert info.value.code == 2


def test_no_compiler_is_refused_by_name(monkeypatch, capsys):
    monkeypatch.setattr(compiled_update.shutil, "which", lambda name: None)
    monkeypatch.delenv("CXX", raising=False)
    with pytest.raises(SystemExit):
        bench.main(["--learners", "aen_td3"])
    assert "C++ compiler" in capsys.readouterr().err

"""benchmarks/step_arithmetic.py: a gradient step's counted FLOPs and its share of the core's matrix-product rate."""

from __future__ import annotations

import importlib.util

import pytest

from tests.benchmark_modules import load_benchmark

bench = load_benchmark("step_arithmetic")


def test_the_core_rate_is_a_rate():
    assert 1e8 < bench.matmul_rate(64, 32, repeats=200) < 1e13  # FLOP/s of one thread: between 0.1 GF and 10 TF


@pytest.mark.skipif(importlib.util.find_spec("sb3_contrib") is None, reason="AEN-CrossQ needs sb3-contrib")
def test_a_learner_without_a_compiled_step_gets_its_eager_share_only(capsys):
    assert bench.main(["--algos", "aen_crossq", "--steps", "2", "--fill", "260"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| aen_crossq"))
    _, _, mflop, eager_ms, share, compiled_ms, compiled_share, _ = row.split("|")
    assert float(mflop) > 10 and float(eager_ms) > 0  # 256-unit critics on a doubled batch: tens of MFLOP
    assert 0 < float(share.strip().rstrip("%")) <= 100
    assert compiled_ms.strip() == compiled_share.strip() == "-"

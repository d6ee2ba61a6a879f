"""benchmarks/profile_team_loop.py: the real team loop's phases, timed inside it (issue 38 item 1)."""

from __future__ import annotations

import time

import pytest

from tests.benchmark_modules import load_benchmark

bench = load_benchmark("profile_team_loop")


def test_a_nested_phase_is_timed_as_its_own_not_its_parents():
    timer = bench.PhaseTimer()

    class Work:
        def outer(self):
            self.spin(0.02)
            return self.inner()

        def inner(self):
            self.spin(0.03)
            return "done"

        @staticmethod
        def spin(seconds):
            end = time.process_time() + seconds
            while time.process_time() < end:
                pass

    work = Work()
    timer.wrap(work, "outer", "outer")
    timer.wrap(work, "inner", "inner")
    timer.wrap(work, "inner", "again")  # a second wrap of the same call is ignored
    assert work.outer() == "done"
    assert timer.totals["inner"] == pytest.approx(0.03, abs=0.01)
    assert timer.totals["outer"] == pytest.approx(0.02, abs=0.01)
    assert "again" not in timer.totals and timer.stack == []


def test_the_table_splits_a_real_lift_team_loop(capsys):
    assert bench.main(["--warmup", "60", "--steps", "8", "--variants", "eager"]) == 0
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in capsys.readouterr().out.splitlines()
            if line.startswith("| ") and not line.startswith("| phase")}
    for phase in ("env step", "act", "AEN estimate stored", "buffer add", "replay sample", "gradient step"):
        assert float(rows[phase].split()[0]) > 0, phase
    assert "compiled program" not in rows  # eager: there is none
    loop = float(rows["**loop step (team.learn)**"].split()[0].strip("*"))
    phases = sum(float(cells.split()[0]) for name, cells in rows.items() if not name.startswith("**"))
    assert phases == pytest.approx(loop, rel=0.05)  # the phases add up to the loop: nothing counted twice or lost

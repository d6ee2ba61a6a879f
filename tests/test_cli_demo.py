"""``sb3-aen demo --quick``: the README's main job end to end on tiny budgets (slow: about a minute)."""

from __future__ import annotations

import json

import pytest
import torch as th

from sb3_aen.cli import main

th.set_num_threads(1)


@pytest.mark.slow
def test_demo_quick_leaves_everything_in_one_folder(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--quick"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["quick"] is True
    for path in (
        "README.md",
        "evaluation.json",
        "figures/cooperative/learning_curves.png",
        "figures/height_trajectories.png",
        "runs/two_arm_lift/aen_td3_seed0/team/manifest.json",
        "runs/cooperative/seeds_aen_td3.json",
    ):
        assert (out / path).exists(), path
    rows = json.loads((out / "evaluation.json").read_text())["evaluations"]
    assert any(r["run"] == "scripted reference lift" for r in rows)
    pytest.importorskip("onnxruntime")
    assert (out / "export" / "two_arm_lift_short_run" / "manifest.json").is_file()
    assert (out / "replay" / "scripted" / "summary.json").is_file()


def test_demo_refuses_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("keep me")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert "is not an earlier demo folder" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--overwrite"]) == 2  # --overwrite does not make it one
    assert (tmp_path / "precious.txt").read_text() == "keep me"
    assert (tmp_path / "precious.txt").read_text() == "keep me"

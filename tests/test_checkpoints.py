"""A resumable checkpoint is one unit: a save cut short at any point is completed or discarded on resume, a
model and a replay buffer from different saves are refused, and logs never repeat the steps a crash lost."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from sb3_aen.workflows import train_run
from sb3_aen.workflows import run_checkpoints as ckpt
from sb3_aen.workflows.runs import RunError, read_run
from sb3_aen.td3 import TD3
from sb3_aen.workflows.training import resume_run, save_model
from sb3_aen.workflows.run_envs import make_single_env

SMALL = {"learning_starts": 20, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}}


def interrupted_single_run(tmp_path: Path) -> tuple[Path, object]:
    """A complete tiny td3 run turned into an interrupted one at 40 of 60 steps, with its model loaded."""
    run = train_run("td3", 0, 40, tmp_path / "run", env="cooperative", model_kwargs=SMALL, eval_freq=20)
    manifest = json.loads((run / "run.json").read_text())
    manifest.update(status="interrupted", timesteps=60, num_timesteps=40)
    (run / "run.json").write_text(json.dumps(manifest))
    model = TD3.load(read_run(run).model_path, env=make_single_env("cooperative", "mujoco", {}), device="cpu")
    return run, model


def test_a_save_cut_after_its_commit_point_is_completed(tmp_path, monkeypatch):
    run, model = interrupted_single_run(tmp_path)
    with monkeypatch.context() as m:
        m.setattr(ckpt, "_complete", lambda run_dir, record: None)  # killed right after the commit record
        save_model(model, "single", run, replay_buffer=True)
    assert (run / ckpt.PENDING_JSON).is_file() and not (run / ckpt.REPLAY_BUFFER).exists()
    with pytest.warns(RuntimeWarning, match="completed a checkpoint save cut short at 40 steps"):
        notes = ckpt.prepare_resume(run, "single")
    assert notes and (run / ckpt.REPLAY_BUFFER).is_file() and (run / ckpt.CHECKPOINT_JSON).is_file()
    assert not list(run.glob(".*tmp*"))


def test_a_save_that_never_finished_is_discarded(tmp_path):
    run, model = interrupted_single_run(tmp_path)
    save_model(model, "single", run, replay_buffer=True)
    good = (run / ckpt.REPLAY_BUFFER).read_bytes()
    (run / ".model.zip.tmp-999.zip").write_bytes(b"half a zip")  # killed before the commit record
    with pytest.warns(RuntimeWarning, match="never finished"):
        ckpt.prepare_resume(run, "single")
    assert not (run / ".model.zip.tmp-999.zip").exists() and (run / ckpt.REPLAY_BUFFER).read_bytes() == good


def test_model_and_buffer_from_different_saves_are_refused(tmp_path):
    run, model = interrupted_single_run(tmp_path)
    save_model(model, "single", run, replay_buffer=True)
    older = (run / ckpt.REPLAY_BUFFER).read_bytes()
    model.replay_buffer.rewards[0] = 123.0  # a different buffer, saved as the next checkpoint
    save_model(model, "single", run, replay_buffer=True)
    (run / ckpt.REPLAY_BUFFER).write_bytes(older)
    with pytest.raises(RunError, match="from different saves"):
        resume_run(run, eval_freq=0)


def test_resume_drops_log_rows_past_the_checkpoint(tmp_path):
    run, model = interrupted_single_run(tmp_path)
    save_model(model, "single", run, replay_buffer=True)
    with open(run / "evaluations.csv") as f:
        header = f.readline().strip().split(",")
    rows_before = (run / "evaluations.csv").read_text().splitlines()
    ahead = {k: "" for k in header}
    ahead["timesteps"] = "50"  # written after the checkpoint at 40 steps, then the process was killed
    with open(run / "evaluations.csv", "a") as f:
        f.write(",".join(ahead[k] for k in header) + "\n")
    with pytest.warns(RuntimeWarning, match="dropped 1 row"):
        ckpt.prepare_resume(run, "single")
    assert (run / "evaluations.csv").read_text().splitlines() == rows_before
    resume_run(run, eval_freq=20)
    steps = [line.split(",")[header.index("timesteps")] for line in (run / "evaluations.csv").read_text().splitlines()[1:]]
    assert steps == sorted(set(steps), key=float)  # no step evaluated twice
    assert not (run / ckpt.CHECKPOINT_JSON).exists() and not (run / ckpt.REPLAY_BUFFER).exists()  # complete now


def test_team_save_cut_between_its_renames_is_restored(tmp_path):
    run = train_run("aen_td3", 0, 40, tmp_path / "team_run", env="cooperative", model_kwargs=SMALL, eval_freq=0)
    team = run / "team"
    shutil.copytree(team, run / ".team.tmp-abc")  # the new checkpoint, complete (its manifest is written last)
    shutil.copytree(team, run / ".team.old-def")
    shutil.rmtree(team)  # killed between os.rename(team, old) and os.rename(tmp, team)
    (run / ".team.tmp-zzz").mkdir()  # an older, unfinished save
    notes = ckpt.repair_checkpoint(run, "team")
    assert team.is_dir() and (team / "manifest.json").is_file()
    assert not list(run.glob(".team.*")) and any("restored team/" in n for n in notes)


# -- issue 28: best/ as one unit, leftovers of saves cut short ----------------------------------------------------
def test_best_is_swapped_in_whole_and_a_cut_save_is_undone_on_resume(tmp_path):
    """Item 4: a kill inside best/'s save leaves the previous best/ whole, never a model beside another manifest."""
    run, _model = interrupted_single_run(tmp_path)
    best = run / "best"
    assert (best / "model.zip").is_file() and (best / "run.json").is_file()
    before = json.loads((best / "run.json").read_text())["num_timesteps"]
    assert not list(run.glob(".best.*"))  # the save left nothing beside it
    # killed mid-save: the new copy is half written (no run.json yet) beside the old best/
    half = run / ".best.tmp-kill"
    half.mkdir()
    (half / "model.zip").write_bytes(b"half a zip")
    with pytest.warns(RuntimeWarning, match=r"removed \.best\.tmp-kill"):
        ckpt.prepare_resume(run, "single")
    assert json.loads((best / "run.json").read_text())["num_timesteps"] == before and not half.exists()
    # killed between the two renames: no best/, the old one aside, the new one complete
    shutil.copytree(best, run / ".best.tmp-new")
    os.rename(best, run / ".best.old-prev")
    with pytest.warns(RuntimeWarning, match=r"restored best/ from \.best\.tmp-new"):
        ckpt.prepare_resume(run, "single")
    assert (best / "run.json").is_file() and not list(run.glob(".best.*"))
    assert read_run(best).status == "complete"


def test_a_kill_during_the_first_save_is_cleaned_before_the_resume_refuses(tmp_path):
    """Item 6: the first save's temporary files (35 MB on the lift) are removed, then the resume says why it cannot."""
    run, _model = interrupted_single_run(tmp_path)
    (run / "model.zip").unlink()
    (run / ".model.zip.tmp-77.zip").write_bytes(b"x" * 1000)
    (run / ".replay_buffer.pkl.tmp-77.pkl").write_bytes(b"x" * 1000)
    (run / "..checkpoint.pending.json.k3j9.tmp.json").write_text("{")  # a kill inside the record's own write
    with pytest.warns(RuntimeWarning), pytest.raises(RunError, match=r"model\.zip is missing"):
        resume_run(run, eval_freq=0)
    assert not list(run.glob(".*tmp*"))


# -- issue 40: a SIGKILL between each step of best/'s save, in a real `train --resume` ----------------------------
# The process kills itself at one point of the save (no random timing): after the model is written into the
# temporary folder (half a copy), after its manifest (a whole copy beside the old best/), after the old best/ is
# renamed aside (no best/), after the new one is renamed in (the old one not yet removed), and midway through
# removing the old one.
_KILL_INSIDE_BEST_SAVE = r"""
import os, shutil, signal, sys
from pathlib import Path
from sb3_aen.common import files
from sb3_aen.workflows import training

point = sys.argv[1]


def die():
    os.kill(os.getpid(), signal.SIGKILL)


def into_best_tmp(path):
    return Path(path).name.startswith(".best.tmp-")


real_save_model, real_write_manifest = training.save_model, training.write_manifest


def save_model(model, kind, folder, **kw):
    out = real_save_model(model, kind, folder, **kw)
    if point == "model" and into_best_tmp(folder):
        die()
    return out


def write_manifest(folder, manifest):
    real_write_manifest(folder, manifest)
    if point == "manifest" and into_best_tmp(folder):
        die()


class Os:  # files.py's os, whose replace dies right after the rename of one step of the swap
    def __getattr__(self, name):
        return getattr(os, name)

    @staticmethod
    def replace(src, dst):
        os.replace(src, dst)
        if (point == "aside" and Path(dst).name.startswith(".best.old-")) or (
                point == "swapped" and into_best_tmp(src) and Path(dst).name == "best"):
            die()


class Shutil:  # files.py's shutil, whose rmtree of the old best/ dies after removing one file
    def __getattr__(self, name):
        return getattr(shutil, name)

    @staticmethod
    def rmtree(path, **kw):
        if point == "removing" and Path(path).name.startswith(".best.old-"):
            next(p for p in Path(path).rglob("*") if p.is_file()).unlink()
            die()
        shutil.rmtree(path, **kw)


training.save_model, training.write_manifest = save_model, write_manifest
files.os, files.shutil = Os(), Shutil()
from sb3_aen.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _best_is_whole(best: Path) -> int:
    """best/ is a whole run folder: complete manifest, config, and a model of the step count it names."""
    info = read_run(best)
    assert info.status == "complete" and (best / "config.json").is_file()
    # a model that loads (saved one env step past the evaluation it won: callbacks.PeriodicEvalCallback._on_step)
    assert TD3.load(best / "model.zip", device="cpu").num_timesteps in (info.num_timesteps, info.num_timesteps + 1)
    return info.num_timesteps


@pytest.mark.parametrize("point", ["model", "manifest", "aside", "swapped", "removing"])
def test_a_sigkill_at_each_step_of_the_best_save_leaves_a_whole_best_and_a_run_that_resumes(tmp_path, point):
    import subprocess
    import sys

    run, model = interrupted_single_run(tmp_path)
    save_model(model, "single", run, replay_buffer=True)  # checkpoint A at 40 of 60 steps
    previous = _best_is_whole(run / "best")
    # earlier evaluations rated low, so the resume's first evaluation (at 60 steps) is a new best and is saved
    evaluations = json.loads((run / "evaluations.json").read_text())
    for row in evaluations["evaluations"]:
        row.update({"return": -1e9, "success": 0.0})
    (run / "evaluations.json").write_text(json.dumps(evaluations))
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))}
    killed = subprocess.run([sys.executable, "-c", _KILL_INSIDE_BEST_SAVE, point, "train", "--resume", str(run),
                             "--no-progress-bar"], capture_output=True, text=True, env=env, timeout=300)
    assert killed.returncode == -9, killed.stderr  # it died inside the save, at that point
    if (run / "best").exists():  # between the two renames there is none until the resume restores it
        assert _best_is_whole(run / "best") in (previous, 60)
    else:
        assert point == "aside"
    notes = ckpt.repair_checkpoint(run, "single")
    assert not list(run.glob(".best.*")), notes  # nothing of the cut save left beside it
    kept = _best_is_whole(run / "best")
    assert kept == {"model": previous, "manifest": previous}.get(point, 60), (point, kept, notes)
    resume_run(run)  # the run resumes from checkpoint A to its total
    info = read_run(run)
    assert info.status == "complete" and info.num_timesteps == 60
    assert _best_is_whole(run / "best") in (previous, 60) and not list(run.glob(".best.*"))


def test_a_best_saved_after_the_checkpoint_still_ranks_on_resume(tmp_path):
    """A kill after a best/ save past the checkpoint: best/ (at 50 steps) is ahead of the evaluations the resume
    keeps (trimmed to the checkpoint's 40). The resume used to rank only against those, and replaced best/ by the
    first model better than them, though worse than best/'s; best/ and the run's best_evaluation then disagreed."""
    run, model = interrupted_single_run(tmp_path)
    save_model(model, "single", run, replay_buffer=True)  # checkpoint A at 40 of 60 steps
    evaluations = json.loads((run / "evaluations.json").read_text())
    for row in evaluations["evaluations"]:  # what the resume keeps: evaluations any new one beats
        row.update({"return": -1e9, "success": 0.0})
    ahead = {**evaluations["evaluations"][-1], "timesteps": 50, "return": 1e9}  # best/'s, trimmed on resume
    evaluations["evaluations"].append(ahead)
    (run / "evaluations.json").write_text(json.dumps(evaluations))
    best = json.loads((run / "best" / "run.json").read_text())
    best.update(num_timesteps=50, final_evaluation=ahead)
    (run / "best" / "run.json").write_text(json.dumps(best))
    resume_run(run)  # evaluations.json trimmed to 40 steps first (checkpoints.truncate_logs)
    info = read_run(run)
    assert info.status == "complete" and info.num_timesteps == 60
    assert read_run(run / "best").num_timesteps == 50  # not replaced by the resume's worse evaluation at 60
    assert info.manifest["best_evaluation"]["timesteps"] == 50
    assert json.loads((run / "evaluations.json").read_text())["best_timesteps"] == 50

"""Writing commands replace only what they wrote: --overwrite never deletes a parent, a sibling, the source or
another kind of folder, and an interrupted --overwrite takes the old run's place only once it completes."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sb3_aen.workflows import train_run
from sb3_aen.workflows.runs import RunError, run_folder_kind
from sb3_aen.workflows.share import share_run
from tests.run_folders import copy_as_trained_run

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"learning_starts": 20, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}}


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def runs(tmp_path) -> Path:
    """``runs/td3`` (a shipped run folder) and a sibling ``runs/notes/`` that is nobody's run."""
    root = tmp_path / "runs"
    copy_as_trained_run(ROOT / "checkpoints" / "td3", root / "td3")
    (root / "notes").mkdir()
    (root / "notes" / "todo.txt").write_text("keep me")
    return root


def test_share_never_replaces_the_source_its_parent_or_another_kind(runs, tmp_path):
    before = snapshot(runs)
    with pytest.raises(RunError, match="holds or lies inside"):
        share_run(runs / "td3", runs, overwrite=True)  # --out runs: the source's parent
    with pytest.raises(RunError, match="inside the run folder"):
        share_run(runs / "td3", runs / "td3" / "copy", overwrite=True)
    with pytest.raises(RunError, match="only replaces a copy written by sb3-aen share"):
        share_run(runs / "td3", runs / "notes", overwrite=True)
    other = tmp_path / "other_run"
    shutil.copytree(runs / "td3", other)
    with pytest.raises(RunError, match="is a run folder of sb3-aen train"):
        share_run(runs / "td3", other, overwrite=True)  # a run, not a copy share wrote
    assert snapshot(runs) == before

    copy = share_run(runs / "td3", tmp_path / "shared")
    assert run_folder_kind(copy) == "share"
    (copy / "stale.txt").write_text("old")
    share_run(runs / "td3", tmp_path / "shared", overwrite=True)  # an earlier copy: replaced as a whole
    assert not (copy / "stale.txt").exists() and run_folder_kind(copy) == "share"
    assert snapshot(runs) == before


def test_train_overwrite_replaces_only_a_run_folder(tmp_path):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("keep me")
    with pytest.raises(RunError, match="only replaces a run folder"):
        train_run("td3", 0, 40, notes, env="cooperative", model_kwargs=SMALL, eval_freq=0, overwrite=True)
    assert (notes / "todo.txt").read_text() == "keep me" and len(list(tmp_path.iterdir())) == 1

    run = train_run("td3", 0, 40, tmp_path / "run", env="cooperative", model_kwargs=SMALL, eval_freq=0)
    again = train_run("td3", 1, 40, run, env="cooperative", model_kwargs=SMALL, eval_freq=0, overwrite=True)
    assert again == run and json.loads((run / "run.json").read_text())["seed"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes", "run"]  # no partial or old folder left


def test_finetune_overwrite_never_replaces_its_parent(tmp_path):
    from sb3_aen.workflows.config import ConfigError
    from sb3_aen.workflows.training import finetune_run

    parent = tmp_path / "aen"
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", parent)
    before = snapshot(parent)
    with pytest.raises((RunError, ConfigError)):
        finetune_run(parent, [0.015], timesteps=5, out_dir=tmp_path, overwrite=True)  # --out: the parent's parent
    assert snapshot(parent) == before


def test_interrupted_overwrite_keeps_the_old_run_and_resume_moves_the_new_one_in(tmp_path):
    run = train_run("td3", 0, 40, tmp_path / "run", env="cooperative", model_kwargs=SMALL, eval_freq=0)
    old = snapshot(run)
    script = Path(sys.executable).with_name("sb3-aen")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "sb3_aen.cli"]
    tiny = ["--set", "learning_starts=20", "batch_size=16", "buffer_size=1000", "policy_kwargs=dict(net_arch=[16])"]
    proc = subprocess.Popen(
        [*cmd, "train", "--algo", "td3", "--env", "cooperative", "--timesteps", "100000", "--out", str(run),
         "--overwrite", "--eval-freq", "0", "--no-progress-bar", "--seed", "5", *tiny],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not list(tmp_path.glob(".run.partial-*/episodes.csv")):
            time.sleep(0.5)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "is untouched until the resumed run completes" in err
    assert snapshot(run) == old  # the old run is intact
    (partial,) = tmp_path.glob(".run.partial-*")
    manifest = json.loads((partial / "run.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["replaces"] == str(run.resolve())
    manifest["timesteps"] = manifest["num_timesteps"] + 10  # finish quickly
    (partial / "run.json").write_text(json.dumps(manifest))

    from sb3_aen.workflows.training import resume_run

    done = resume_run(partial, eval_freq=0)
    assert done == run and not partial.exists()
    final = json.loads((run / "run.json").read_text())
    assert final["seed"] == 5 and final["status"] == "complete" and "replaces" not in final
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_export_never_replaces_a_team_checkpoint_and_keeps_what_it_did_not_write(tmp_path, capsys):
    from sb3_aen.cli import main

    run = tmp_path / "aen"
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", run)
    before = snapshot(run)
    assert main(["export", str(run), "--out", str(run / "team"), "--overwrite"]) == 2  # a team checkpoint
    assert "is or holds the checkpoint" in capsys.readouterr().err
    assert snapshot(run) == before

    out = tmp_path / "exported"
    assert main(["export", str(run), "--out", str(out)]) == 0
    (out / "deploy_runs").mkdir()
    (out / "deploy_runs" / "summary.json").write_text("{}")  # written by deploy, not by export
    (out / "notes.txt").write_text("keep me")
    graphs = sorted(p.name for p in out.glob("*.onnx"))
    assert main(["export", str(run), "--out", str(out)]) == 2  # exists: only with --overwrite
    assert "already exists" in capsys.readouterr().err
    assert main(["export", str(run), "--out", str(out), "--overwrite"]) == 0
    assert (out / "deploy_runs" / "summary.json").read_text() == "{}" and (out / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in out.glob("*.onnx")) == graphs
    assert not list(tmp_path.glob(".exported.*"))
    other = tmp_path / "other"
    shutil.copytree(run, other)
    assert main(["export", str(run), "--out", str(other), "--overwrite"]) == 2  # a run folder, not an export
    assert "only replaces an earlier export" in capsys.readouterr().err


def test_evaluate_json_and_video_out_never_overwrite_silently(tmp_path, capsys):
    from sb3_aen.cli import main

    run = tmp_path / "td3"
    shutil.copytree(ROOT / "checkpoints" / "td3", run)
    notes = tmp_path / "notes.json"
    notes.write_text('{"mine": 1}')
    target = tmp_path / "eval.json"
    args = ["evaluate", str(run), "--set", "horizon=2", "--json"]
    assert main([*args, str(target)]) == 0
    assert main([*args, str(target)]) == 2 and "already exists; pass --overwrite" in capsys.readouterr().err
    assert main([*args, str(target), "--overwrite"]) == 0  # an earlier evaluation: replaced
    assert main([*args, str(notes), "--overwrite"]) == 2 and "not an earlier evaluation JSON" in capsys.readouterr().err
    assert notes.read_text() == '{"mine": 1}'
    video = tmp_path / "clip.gif"
    video.write_bytes(b"GIF89a")
    for argv, message in (
        (["video", str(run), "--out", str(video), "--max-steps", "1"], "already exists"),
        (["video", str(run), "--out", str(tmp_path), "--max-steps", "1"], "must end in .gif or .mp4"),
    ):
        assert main(argv) == 2 and message in capsys.readouterr().err
    assert video.read_bytes() == b"GIF89a"


def test_evaluate_keeps_a_run_record_another_evaluation_wrote_unless_overwrite(tmp_path, capsys):
    """Issue 39: `evaluate` of a copied shipped folder replaced its committed judge record without a word. The run's
    own record is now replaced only by the same evaluation rerun; one another version or other settings wrote is
    kept (refused in one line, before anything runs) unless --overwrite, as `--json FILE` is."""
    from sb3_aen.cli import main

    run = tmp_path / "td3"
    shutil.copytree(ROOT / "checkpoints" / "td3", run)
    committed = run / "evaluation_mujoco_reference.json"
    before = committed.read_bytes()
    assert main(["evaluate", str(run), "--physics", "reference"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{committed} holds an evaluation written without a judge record" in err[0], err
    assert "it is kept: pass --overwrite" in err[0] and committed.read_bytes() == before
    # a record this version wrote: rerun with the same settings, replaced as before; with others, kept
    args = ["evaluate", str(run), "--set", "horizon=2"]
    record = run / "evaluation_mujoco_custom.json"
    assert main(args) == 0 and json.loads(record.read_text())["judge"]["episodes"] == 1
    assert main(args) == 0 and f"written: {record}" in capsys.readouterr().out
    for other, why in ((["--episodes", "2"], "of other settings (episodes)"),
                       (["--set", "horizon=3"], "of other settings (env_kwargs)")):
        assert main([*args, *other]) == 2 and why in capsys.readouterr().err
        assert json.loads(record.read_text())["judge"]["episodes"] == 1
    assert main([*args, "--episodes", "2", "--overwrite"]) == 0
    assert json.loads(record.read_text())["judge"]["episodes"] == 2


def test_deploy_logs_are_a_fresh_folder_replaced_only_when_it_is_a_deploy_output(tmp_path, capsys):
    from sb3_aen.cli import main

    out = tmp_path / "deploy_out"
    args = ["deploy", "--sim", "--scripted", "--policy-steps", "2", "--out", str(out)]
    assert main(args) in (0, 1)  # 1: two policy steps do not lift the pot; the logs are written either way
    assert (out / "summary.json").is_file()
    (out / "events.csv").write_text("stale safe stop of an older run\\n")
    assert main(args) == 2 and "pass --overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) in (0, 1)
    assert not (out / "events.csv").exists() and (out / "summary.json").is_file()  # no stale log survives
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("keep me")
    assert main([*args[:-1], str(notes), "--overwrite"]) == 2
    assert "not an earlier deploy output" in capsys.readouterr().err and (notes / "todo.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deploy_out", "notes"]


def _sigkill_a_deploy_once_it_writes(export: Path, policy_steps: int = 200) -> None:
    """Start `deploy EXPORT --sim` and SIGKILL it as soon as its temporary log folder exists."""
    script = Path(sys.executable).with_name("sb3-aen")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "sb3_aen.cli"]
    proc = subprocess.Popen([*cmd, "deploy", str(export), "--sim", "--policy-steps", str(policy_steps)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 120
        while not list(export.glob(".deploy_runs.tmp-*")) and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.01)
        assert proc.poll() is None, "the deploy ended before it could be killed"
        proc.kill()
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert list(export.glob(".deploy_runs.tmp-*")), "the kill should have left the deploy's temporary folder"


def test_a_sigkilled_deploy_leaves_nothing_a_later_deploy_or_export_keeps(tmp_path, capsys):
    """Issue 40 item 3: a SIGKILLed `deploy --sim` left `EXPORT/.deploy_runs.tmp-*`, which no later deploy or
    `export --overwrite` removed, and the new export carried it."""
    from sb3_aen.cli import main

    run = shutil.copytree(ROOT / "checkpoints" / "aen_td3", tmp_path / "aen")
    export = tmp_path / "exported"
    assert main(["export", str(run), "--out", str(export), "--parity-samples", "0"]) == 0
    _sigkill_a_deploy_once_it_writes(export)
    assert main(["deploy", str(export), "--sim", "--policy-steps", "2"]) in (0, 1)  # 2 steps lift nothing
    assert (export / "deploy_runs" / "summary.json").is_file()
    assert sorted(p.name for p in export.glob(".*")) == [], sorted(p.name for p in export.glob(".*"))
    _sigkill_a_deploy_once_it_writes(export)
    assert main(["export", str(run), "--out", str(export), "--parity-samples", "0", "--overwrite"]) == 0
    assert sorted(p.name for p in export.glob(".*")) == [] and (export / "deploy_runs" / "summary.json").is_file()
    assert not list(tmp_path.glob(".exported.*"))


def test_only_a_dead_deploys_temporary_folders_are_leftovers(tmp_path):
    """What `deploy` removes beside its destination: its own name's folders, of deploys no longer running; a folder
    without a pid (made before issue 40, or by another command's temp_folder) only when it holds deploy logs alone."""
    import os

    from sb3_aen.deploy.outputs import is_leftover, remove_leftovers

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    folders = {name: tmp_path / name for name in (
        f".deploy_runs.tmp-{dead.pid}-abc123", f".deploy_runs.old-{dead.pid}", f".deploy_runs.tmp-{os.getppid()}-x1",
        ".deploy_runs.tmp-k3j9ab_z", ".run.tmp-q1w2e3r4", f".other.tmp-{dead.pid}-abc123")}
    for folder in folders.values():
        folder.mkdir()
    (folders[".deploy_runs.tmp-k3j9ab_z"] / "run0_interp.csv").write_text("t\n")
    (folders[".run.tmp-q1w2e3r4"] / "model.zip").write_bytes(b"PK")  # a live train's, by the same naming
    removed = sorted(p.name for p in remove_leftovers(tmp_path, "deploy_runs"))
    assert removed == sorted([f".deploy_runs.tmp-{dead.pid}-abc123", f".deploy_runs.old-{dead.pid}",
                              ".deploy_runs.tmp-k3j9ab_z"])
    assert not is_leftover(folders[".run.tmp-q1w2e3r4"]) and is_leftover(folders[f".other.tmp-{dead.pid}-abc123"])
    assert folders[f".deploy_runs.tmp-{os.getppid()}-x1"].is_dir()  # a running deploy's (the parent process here)


def test_demo_never_deletes_a_folder_that_is_not_a_demo(tmp_path):
    from sb3_aen.workflows.config import ConfigError
    from sb3_aen.demo import run_demo

    (tmp_path / "todo.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not an earlier demo folder"):
        run_demo(tmp_path, quick=True, overwrite=True)
    assert (tmp_path / "todo.txt").read_text() == "keep me"


def test_written_files_follow_the_umask_not_mkstemps_0600(tmp_path):
    import os
    import stat

    from sb3_aen.cli import main

    old = os.umask(0o022)
    try:
        run = train_run("aen_td3", 0, 30, tmp_path / "run", env="cooperative", model_kwargs=SMALL, eval_freq=0)
        assert main(["share", str(run), "--out", str(tmp_path / "shared")]) == 0
        lift = tmp_path / "lift"
        shutil.copytree(ROOT / "checkpoints" / "aen_td3", lift)
        assert main(["export", str(lift), "--out", str(tmp_path / "exported"), "--parity-samples", "0"]) == 0
    finally:
        os.umask(old)
    for root in (run, tmp_path / "shared", tmp_path / "exported"):
        for path in [root, *root.rglob("*")]:
            mode = stat.S_IMODE(path.stat().st_mode)
            assert mode == (0o755 if path.is_dir() else 0o644), (str(path), oct(mode))


def test_a_runs_own_history_a_text_file_and_foreign_folders_are_never_replaced(tmp_path, capsys):
    """Issue 28 item 5: evaluate --json onto RUN/evaluations.json, video --overwrite onto a text file named .gif,
    plot --out onto a user's figure, a run folder, an export or a checkout."""
    from sb3_aen.cli import main

    run = tmp_path / "td3"
    shutil.copytree(ROOT / "checkpoints" / "td3", run)
    history = run / "evaluations.json"
    history.write_text(json.dumps({"evaluations": [{"timesteps": 100, "return": 1.0}]}))
    before = history.read_bytes()
    assert main(["evaluate", str(run), "--set", "horizon=2", "--json", str(history), "--overwrite"]) == 2
    assert "not an earlier evaluation JSON" in capsys.readouterr().err and history.read_bytes() == before
    text = tmp_path / "notes.gif"
    text.write_text("my notes, misnamed")
    assert main(["video", str(run), "--out", str(text), "--overwrite", "--max-steps", "1"]) == 2
    assert "not an earlier video" in capsys.readouterr().err and text.read_text() == "my notes, misnamed"

    figures = tmp_path / "figures"
    figures.mkdir()
    (figures / "learning_curves.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"a user's figure")
    plot = ["plot", str(run), "--out"]
    assert main([*plot, str(figures), "--no-trajectories"]) == 2
    assert "already holds learning_curves.png; pass --overwrite" in capsys.readouterr().err
    assert (figures / "learning_curves.png").read_bytes().endswith(b"a user's figure")
    (tmp_path / "fake").mkdir()
    (tmp_path / "fake" / "learning_curves.png").write_text("not a png")
    checkout = tmp_path / "checkout"
    checkout.mkdir()
    (checkout / "pyproject.toml").write_text("[project]\n")
    for out, message in ((run, "is a run folder (run.json)"), (checkout, "is a source checkout (pyproject.toml)"),
                         (tmp_path / "fake", "learning_curves.png is not a PNG figure"),
                         (text, "is a file; give a folder")):
        snap = snapshot(out) if out.is_dir() else {"": out.read_bytes()}
        assert main([*plot, str(out), "--no-trajectories", "--overwrite"]) == 2
        assert message in capsys.readouterr().err
        assert (snapshot(out) if out.is_dir() else {"": out.read_bytes()}) == snap
    trained = train_run("td3", 0, 60, tmp_path / "trained", env="cooperative", model_kwargs=SMALL, eval_freq=0)
    assert main(["plot", str(trained), "--out", str(figures), "--overwrite"]) == 0  # an earlier figure: replaced
    assert not (figures / "learning_curves.png").read_bytes().endswith(b"a user's figure")


def test_resuming_an_overwrite_whose_target_became_something_else_is_refused_up_front(tmp_path):
    """Issue 28: it used to train to the end, then fail and leave the finished run hidden in .r.partial-*."""
    from sb3_aen.workflows.training import resume_run

    run = train_run("td3", 0, 40, tmp_path / "run", env="cooperative", model_kwargs=SMALL, eval_freq=0)
    partial = tmp_path / ".r.partial-9"
    shutil.copytree(run, partial)
    target = tmp_path / "r"
    target.mkdir()
    (target / "manifest.json").write_text(json.dumps({"format": "sb3-aen-policy"}))  # an export took its place
    manifest = json.loads((partial / "run.json").read_text())
    manifest.update(status="interrupted", timesteps=manifest["num_timesteps"] + 10, replaces=str(target.resolve()))
    (partial / "run.json").write_text(json.dumps(manifest))
    def files_of_the_run() -> dict[str, bytes]:  # the lock file is the training process's, not the run's data
        return {k: v for k, v in snapshot(partial).items() if k != ".lock"}

    before = snapshot(target), files_of_the_run()
    with pytest.raises(RunError, match=r"this interrupted --overwrite run is kept in .*\.r\.partial-9"):
        resume_run(partial)
    assert (snapshot(target), files_of_the_run()) == before


def _non_atomic_writes(source: str) -> list[str]:
    """Calls in ``source`` that write a file in place: ``write_text`` / ``write_bytes``, or ``open(.., "w")`` and
    ``savefig(..)`` on anything but the temporary name ``atomic_path`` hands out (``tmp``)."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
        first = node.args[0] if node.args else None
        on_tmp = isinstance(first, ast.Name) and first.id == "tmp"
        mode = node.args[1] if len(node.args) > 1 else next((k.value for k in node.keywords if k.arg == "mode"), None)
        writes = isinstance(mode, ast.Constant) and isinstance(mode.value, str) and set(mode.value) & set("wax")
        if name in ("write_text", "write_bytes") or (name in ("savefig",) and not on_tmp) or (
            name == "open" and writes and not on_tmp
        ):
            found.append(f"line {node.lineno}: {ast.unparse(node)[:80]}")
    return found


def test_benchmarks_write_their_tables_logs_and_plots_atomically():
    # A table a benchmark rewrites (a study's learning_table.md, a probe's CSV) is never left half-written by a
    # crash or a second writer: each goes through sb3_aen.common.files (atomic_write / atomic_path).
    offenders = {p.name: _non_atomic_writes(p.read_text()) for p in sorted((ROOT / "benchmarks").glob("*.py"))}
    assert {k: v for k, v in offenders.items() if v} == {}
    assert len(_non_atomic_writes('Path("t.md").write_text("x")\nopen(out, "w")\nfig.savefig(path)')) == 3  # it sees them


# -- issue 40 (round three) ------------------------------------------------------------------------------------------
SEEDS = ["seeds", "--algo", "td3", "--seeds", "0", "--env", "cooperative", "--timesteps", "10", "--eval-freq", "0"]


@pytest.fixture
def nothing_trains(monkeypatch):
    """Guard: a seeds command that gets as far as running seeds (writing folders, the summary) fails the test there,
    so a refusal that does not come fails the test without writing anywhere (the root included)."""
    from sb3_aen.workflows import seeds

    def must_not_run(*args, **kwargs):
        raise AssertionError("the command went on to run seeds (and write) where it should have refused")

    monkeypatch.setattr(seeds, "_run_plan", must_not_run)


@pytest.mark.parametrize("resume", [True, False], ids=["resume", "plain"])
def test_seeds_never_deletes_or_replaces_what_sb3_aen_did_not_write(tmp_path, capsys, nothing_trains, resume):
    """Issue 40 item 1: `seeds --resume` deleted a user's folder named `<algo>_seed<N>` (or one with a foreign
    run.json) as a "broken" seed, and rewrote a user's own `seeds_<algo>.json`."""
    from sb3_aen.cli import main

    flag = ["--resume"] if resume else []
    out = tmp_path / "U"
    (out / "td3_seed0").mkdir(parents=True)
    (out / "td3_seed0" / "notes.txt").write_text("notes")
    for content in (None, json.dumps({"status": "running"}), json.dumps({"format": "sb3_aen.run", "status": "x"})):
        if content is not None:
            (out / "td3_seed0" / "run.json").write_text(content)
        before = snapshot(out)
        assert main([*SEEDS, "--out", str(out), *flag]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "td3_seed0 was not written by sb3-aen" in err, err
        assert snapshot(out) == before
    shutil.rmtree(out / "td3_seed0")
    (out / "seeds_td3.json").write_text('{"mine": 1}')
    assert main([*SEEDS, "--out", str(out), *flag]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "seeds_td3.json is not a summary written by sb3-aen seeds" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["seeds_td3.json"]
    assert (out / "seeds_td3.json").read_text() == '{"mine": 1}'


def test_what_seeds_wrote_is_still_its_own():
    """The marks item 1 reads: the summary seeds writes carries its format; one from before the mark is known by its
    shape; a run folder sb3-aen wrote (or left empty) is a seed, anything else is not."""
    from sb3_aen.workflows.seeds import is_seeds_summary, summarize_seeds

    summary = summarize_seeds([{"seed": 0, "status": "complete", "success": True}], "td3")
    assert summary["format"] == "sb3_aen.seeds"
    legacy = {k: v for k, v in summary.items() if k not in ("format", "format_version")}
    assert is_seeds_summary(summary, "td3") and is_seeds_summary(legacy, "td3")
    assert not is_seeds_summary(summary, "aen_td3") and not is_seeds_summary({"mine": 1}, "td3")
    assert not is_seeds_summary([summary], "td3")


def test_seeds_and_plot_never_write_into_the_root_or_a_source_tree(tmp_path, capsys, nothing_trains, monkeypatch):
    """Issue 40 item 11: `seeds --out /` and `--out <checkout>` wrote td3_seed0/ and seeds_td3.json there;
    `plot --out /` wrote PNGs into /, and `plot --out <symlink to a data folder>` into it."""
    from sb3_aen.cli import main
    from sb3_aen.workflows import plotting

    checkout = tmp_path / "checkout"
    checkout.mkdir()
    (checkout / "setup.py").write_text("")
    holds_package = tmp_path / "src"
    (holds_package / "mypkg").mkdir(parents=True)
    (holds_package / "mypkg" / "__init__.py").write_text("")
    package = Path(plotting.__file__).parents[1]  # sb3_aen/ itself
    root_before = sorted(os.listdir("/"))
    cases = [(Path("/"), "is the filesystem root"), (ROOT, "is a source checkout"),
             (checkout, "is a source checkout (setup.py)"), (holds_package, "holds a Python package (mypkg/__init__.py)"),
             (package, "is or holds a Python package (__init__.py)"), (package / "presets", "inside the sb3_aen package")]
    for out, message in cases:
        before = snapshot(out) if out != Path("/") and out != ROOT else None
        assert main([*SEEDS, "--out", str(out)]) == 2, out
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err and "--out" in err, (out, err)
        assert before is None or snapshot(out) == before

    def must_not_draw(*args, **kwargs):
        raise AssertionError("plot went on to draw (and write) where it should have refused")

    monkeypatch.setattr(plotting, "plot_learning_curves", must_not_draw)
    run = tmp_path / "td3"
    shutil.copytree(ROOT / "checkpoints" / "td3", run)
    data = tmp_path / "data"
    data.mkdir()
    (data / "measurements.csv").write_text("t,x\n0,1\n")
    (tmp_path / "to_data").symlink_to(data, target_is_directory=True)
    for out, message in [*cases, (tmp_path / "to_data", "is a symlink to")]:
        assert main(["plot", str(run), "--out", str(out), "--no-trajectories", "--overwrite"]) == 2, out
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, (out, err)
    assert sorted(p.name for p in data.iterdir()) == ["measurements.csv"]
    assert sorted(os.listdir("/")) == root_before


def test_plot_follows_a_symlink_to_an_earlier_plot_folder(tmp_path, capsys):
    """The one symlink plot writes through: to a folder of its own earlier figures (kept where a link points)."""
    from sb3_aen.cli import main

    run = tmp_path / "td3"
    shutil.copytree(ROOT / "checkpoints" / "td3", run)
    (run / "episodes.csv").write_text("episode,timesteps,return\n1,10,0.5\n2,20,0.7\n3,30,0.9\n")
    figures = tmp_path / "figures"
    assert main(["plot", str(run), "--out", str(figures), "--no-trajectories"]) == 0
    (tmp_path / "latest").symlink_to(figures, target_is_directory=True)
    stamp = (figures / "learning_curves.png").stat().st_mtime_ns
    assert main(["plot", str(run), "--out", str(tmp_path / "latest"), "--no-trajectories", "--overwrite"]) == 0
    capsys.readouterr()
    assert (figures / "learning_curves.png").stat().st_mtime_ns != stamp and (tmp_path / "latest").is_symlink()


def test_an_overwrite_never_swaps_in_over_a_run_that_went_live_meanwhile(tmp_path):
    """Issue 40 item 2, the late half: a run that another process started training while an --overwrite ran is not
    replaced when the new run is swapped in; the finished new run is kept beside it and named."""
    from sb3_aen.workflows.runs import commit_run_dir, prepare_run_dir

    run = copy_as_trained_run(ROOT / "checkpoints" / "td3", tmp_path / "R")
    final, work = prepare_run_dir(run, overwrite=True)
    (work / "run.json").write_text('{"new": true}')
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom sb3_aen.workflows.locks import run_lock\n"
         "with run_lock(sys.argv[1]):\n    print('held', flush=True)\n    time.sleep(120)", str(run)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = {k: v for k, v in snapshot(run).items() if k != ".lock"}
        with pytest.raises(RunError, match=rf"{run} is being trained by pid {holder.pid}.*kept in .*\.R\.partial-"):
            commit_run_dir(final, work)
        assert {k: v for k, v in snapshot(run).items() if k != ".lock"} == before
        assert json.loads((work / "run.json").read_text()) == {"new": True}
    finally:
        holder.kill()
        holder.wait()

"""The two shared helpers of sb3_aen.common: atomic files and folders (files.py), objects named by strings (imports.py)."""

from __future__ import annotations

import collections
import os
import stat
import sys
from pathlib import Path

import pytest

from sb3_aen.common import files
from sb3_aen.common.files import atomic_path, atomic_write, replace_folder, temp_folder
from sb3_aen.common.imports import import_object


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# -- atomic files -----------------------------------------------------------------------------------------------
def test_atomic_write_text_and_bytes_with_the_permissions_of_an_ordinary_file(tmp_path, umask_022):
    text = atomic_write(tmp_path / "sub" / "a.json", '{"x": 1}\r\n')  # the folder is created, newlines kept
    binary = atomic_write(tmp_path / "b.bin", b"\x00\x01")
    assert text.read_bytes() == b'{"x": 1}\r\n' and binary.read_bytes() == b"\x00\x01"
    assert mode(text) == mode(binary) == 0o644  # not mkstemp's 0600
    atomic_write(binary, "é")
    assert binary.read_bytes() == "é".encode() and mode(binary) == 0o644
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "sub") == []


def test_atomic_path_keeps_the_suffix_and_leaves_the_old_file_on_an_error(tmp_path, umask_022):
    target = tmp_path / "plot.png"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp.name.startswith(".plot.png.")
        tmp.write_bytes(b"half")
        raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old" and leftovers(tmp_path) == []
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new" and mode(target) == 0o644 and leftovers(tmp_path) == []


def test_atomic_write_follows_another_umask(tmp_path):
    old = os.umask(0o077)
    try:
        path = atomic_write(tmp_path / "private.txt", "x")
        folder = temp_folder(tmp_path / "out")
    finally:
        os.umask(old)
    assert mode(path) == 0o600 and mode(folder) == 0o700


# -- atomic folders ---------------------------------------------------------------------------------------------
def make_folder(path: Path, content: str) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "data.txt").write_text(content)
    (path / "manifest.json").write_text("{}")  # written last: the folder is complete
    return path


def is_complete(path: Path, content: str) -> bool:
    return (path / "data.txt").read_text() == content and (path / "manifest.json").is_file()


def test_temp_folder_is_a_sibling_with_the_permissions_of_an_ordinary_folder(tmp_path, umask_022):
    tmp = temp_folder(tmp_path / "new" / "team")
    assert tmp.parent == tmp_path / "new" and tmp.name.startswith(".team.tmp-") and tmp.is_dir()
    assert mode(tmp) == 0o755  # not mkdtemp's 0700


def test_replace_folder_moves_in_a_new_folder_and_replaces_an_old_one(tmp_path, umask_022):
    final = tmp_path / "run"
    assert replace_folder(make_folder(temp_folder(final), "first"), final) == final
    assert is_complete(final, "first") and mode(final) == 0o755
    replace_folder(make_folder(temp_folder(final), "second"), final)
    assert is_complete(final, "second") and sorted((final).iterdir()) == [final / "data.txt", final / "manifest.json"]
    assert leftovers(tmp_path) == []  # neither the temporary nor the old folder stays


class Crash(BaseException):
    """The process dies here: nothing after it runs (not even an ``except`` clause that renames)."""


def crash_at_rename(monkeypatch, n: int) -> list:
    """Make ``os.replace`` in sb3_aen.common.files work ``n - 1`` times, then kill the process at every later call."""
    calls: list = []
    real = os.replace

    def replace(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if len(calls) >= n:
            raise Crash
        real(src, dst)

    monkeypatch.setattr(files.os, "replace", replace)
    return calls


def test_a_crash_between_the_two_renames_leaves_the_old_and_the_new_folder_complete(tmp_path, monkeypatch):
    final = make_folder(tmp_path / "team", "old")
    new = make_folder(temp_folder(final), "new")
    calls = crash_at_rename(monkeypatch, 2)
    with pytest.raises(Crash):
        replace_folder(new, final)
    assert calls[0][0] == "team" and calls[0][1].startswith(".team.old-") and calls[1] == (new.name, "team")
    monkeypatch.undo()
    assert not final.exists()
    (old,) = tmp_path.glob(".team.old-*")
    assert is_complete(old, "old") and is_complete(new, "new")
    # the names are the ones the resume's repair looks for: it moves the complete new folder in
    from sb3_aen.workflows.run_checkpoints import repair_checkpoint

    notes = repair_checkpoint(tmp_path, "team")
    assert is_complete(final, "new") and leftovers(tmp_path) == [] and any("restored team/" in n for n in notes)


def test_a_fine_tune_stage_cut_between_its_renames_is_restored_though_its_name_has_dots(tmp_path, monkeypatch):
    # stages/delta_0.015_force_30/ is swapped in like a snapshot; its dots must not hide it from the repair
    from sb3_aen.workflows.run_checkpoints import repair_checkpoint

    make_folder(tmp_path / "team", "team")
    final = tmp_path / "stages" / "delta_0.015_force_30"
    for folder, content in ((final, "old"), (temp_folder(final), "new")):
        folder.mkdir(exist_ok=True)
        (folder / "data.txt").write_text(content)
        (folder / "run.json").write_text("{}")  # a run folder's mark of a complete copy
    crash_at_rename(monkeypatch, 2)
    with pytest.raises(Crash):
        replace_folder(next((tmp_path / "stages").glob(".*.tmp-*")), final)
    monkeypatch.undo()
    assert not final.exists()
    notes = repair_checkpoint(tmp_path, "team")
    assert (final / "data.txt").read_text() == "new" and leftovers(tmp_path / "stages") == []
    assert any(n.startswith("stages/: restored delta_0.015_force_30/") for n in notes), notes


@pytest.mark.parametrize("at", [1, 2])
def test_a_crash_at_either_rename_never_leaves_a_half_folder(tmp_path, monkeypatch, at):
    final = make_folder(tmp_path / "out", "old")
    new = make_folder(temp_folder(final), "new")
    crash_at_rename(monkeypatch, at)
    with pytest.raises(Crash):
        replace_folder(new, final)
    monkeypatch.undo()
    folders = [p for p in tmp_path.iterdir() if p.is_dir()]
    complete = {c for c in ("old", "new") if any(is_complete(p, c) for p in folders)}
    assert complete == {"old", "new"}  # each folder is whole, wherever the crash left it
    assert final.exists() == (at == 1) and (at == 2 or is_complete(final, "old"))


def test_an_error_in_the_second_rename_puts_the_old_folder_back(tmp_path, monkeypatch):
    final = make_folder(tmp_path / "export", "old")
    new = make_folder(temp_folder(final), "new")
    real, calls = os.replace, []

    def replace(src, dst):
        calls.append(src)
        if len(calls) == 2:
            raise OSError("disk full")
        real(src, dst)

    monkeypatch.setattr(files.os, "replace", replace)
    with pytest.raises(OSError, match="disk full"):
        replace_folder(new, final)
    assert is_complete(final, "old") and is_complete(new, "new") and not list(tmp_path.glob(".export.old-*"))


# -- objects named by strings -----------------------------------------------------------------------------------
def test_import_object_reads_both_forms():
    from sb3_aen.multiagent import team_checkpoint

    assert import_object("sb3_aen.multiagent.team_checkpoint:load_team") is team_checkpoint.load_team
    assert import_object("sb3_aen.multiagent.team_checkpoint.load_team") is team_checkpoint.load_team
    assert import_object("os.path:join") is os.path.join and import_object("os.path.join") is os.path.join
    # a dotted qualname after the colon, or all dots
    assert import_object("collections:OrderedDict.fromkeys") == collections.OrderedDict.fromkeys
    assert import_object("collections.OrderedDict.fromkeys") == collections.OrderedDict.fromkeys
    assert import_object("sb3_aen.registry") is sys.modules["sb3_aen.registry"]
    # the old names keep working
    from sb3_aen import registry

    assert registry.import_object is import_object and team_checkpoint.import_qualname(team_checkpoint.qualname(Path)) is Path


def test_import_object_names_what_is_missing():
    with pytest.raises(ModuleNotFoundError, match=r"cannot import 'no_such_pkg\.mod:Thing': no module named 'no_such_pkg'$"):
        import_object("no_such_pkg.mod:Thing")
    with pytest.raises(ModuleNotFoundError, match=r"cannot import 'sb3_aen\.no_such_module:X': no module named 'sb3_aen\.no_"):
        import_object("sb3_aen.no_such_module:X")
    with pytest.raises(ModuleNotFoundError, match="no module named 'no_such_pkg'"):
        import_object("no_such_pkg.mod.Thing")
    with pytest.raises(AttributeError, match=r"'sb3_aen\.registry' has no attribute 'NoSuchClass'"):
        import_object("sb3_aen.registry:NoSuchClass")
    with pytest.raises(AttributeError, match=r"'sb3_aen\.registry' has no attribute 'NoSuchClass'"):
        import_object("sb3_aen.registry.NoSuchClass")
    with pytest.raises(AttributeError, match=r"'collections:OrderedDict' has no attribute 'nope'"):
        import_object("collections:OrderedDict.nope")
    with pytest.raises(ValueError):
        import_object("")


def test_import_object_names_the_missing_dependency_of_a_module_that_exists(tmp_path, monkeypatch):
    (tmp_path / "needs_a_missing_package.py").write_text("import no_such_dependency_xyz\nThing = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    for spec in ("needs_a_missing_package:Thing", "needs_a_missing_package.Thing"):
        with pytest.raises(ModuleNotFoundError, match="no_such_dependency_xyz") as info:
            import_object(spec)
        assert info.value.name == "no_such_dependency_xyz" and "needs_a_missing_package" in str(info.value)

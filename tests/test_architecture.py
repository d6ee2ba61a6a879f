"""The layers of sb3-aen and the direction of its imports (docs/architecture.md): a lower layer never imports a higher one.

Read from the source (``ast``), module-level and in-function imports alike, so a lazy import cannot hide an
upward dependency. A new top-level module must be given a layer here (the test fails until it is).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_aen"

# lowest first; a module may import modules of its own layer (number) or of lower ones
LAYERS: dict[str, int] = {
    "version": 0,
    "presets": 0,  # the hyperparameter files (package data)
    "pretrained": 0,  # the shipped teams (package data: policy-only run folders)
    "common": 0,  # shared pieces: observation layout, exploration, atomic files, interrupts, the AEN mixin
    "envs": 1,  # the lift and the cooperative bar-lift (PettingZoo / gymnasium)
    "registry": 2,  # the table of algorithms: names classes as strings, imports nothing eagerly
    "td3": 2,
    "aen_td3": 2,
    "aen_sac": 2,
    "aen_tqc": 2,  # on sb3-contrib's TQC
    "aen_crossq": 2,  # on sb3-contrib's CrossQ
    "multiagent": 3,  # the Coordinator, per-agent views, make_team
    "deploy": 4,  # the standalone 20 Hz controller (numpy + onnxruntime at run time)
    "export": 5,  # checkpoint -> ONNX + deployment manifest
    "workflows": 6,  # train / finetune / resume / evaluate / seeds / plots on run folders
    "callbacks": 6,  # the public name of workflows.run_callbacks
    "zoo": 7,  # the rl-zoo3 plugin
    "cli": 8,  # command lines: sb3-aen, its demo, sb3-aen deploy
    "demo": 8,
    "deploy.cli": 8,
}
FACADE = "sb3_aen"  # the package's __init__ re-exports the public API; only it may import from every layer


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> str:
    """``sb3_aen.deploy.cli`` -> ``deploy.cli``; ``sb3_aen.workflows.training`` -> ``workflows``."""
    parts = module.split(".")[1:]
    if not parts:
        return FACADE
    return "deploy.cli" if parts[:2] == ["deploy", "cli"] else parts[0]


def imported_modules(tree: ast.AST) -> list[tuple[str, int]]:
    """Every ``sb3_aen`` module imported anywhere in ``tree`` (``from sb3_aen import registry`` -> registry)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == "sb3_aen"]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.split(".")[0] == "sb3_aen":
            if node.module == "sb3_aen":
                found += [(f"sb3_aen.{a.name}", node.lineno) for a in node.names]
            else:
                found.append((node.module, node.lineno))
    return found


def _sources() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_layer():
    unknown = {layer_of(module_name(p)) for p in _sources()} - set(LAYERS) - {FACADE}
    assert not unknown, f"give these modules a layer in tests/test_architecture.py and docs/architecture.md: {unknown}"


def upward_imports() -> list[str]:
    bad = []
    for path in _sources():
        here = layer_of(module_name(path))
        if here == FACADE:
            continue
        for target, line in imported_modules(ast.parse(path.read_text())):
            there = layer_of(target)
            if there == here or there not in LAYERS:  # the facade's own submodules are checked as themselves
                continue
            if there == FACADE or LAYERS[there] > LAYERS[here]:
                bad.append(f"{module_name(path)}:{line} ({here}) imports {target} ({there})")
    return bad


def test_imports_point_down_the_layers():
    assert upward_imports() == []


def test_the_checker_sees_an_upward_import(tmp_path):
    tree = ast.parse("def f():\n    from sb3_aen.workflows.training import train_run\nfrom sb3_aen import registry\n")
    found = dict(imported_modules(tree))
    assert found == {"sb3_aen.workflows.training": 2, "sb3_aen.registry": 3}
    assert LAYERS[layer_of("sb3_aen.workflows.training")] > LAYERS[layer_of("sb3_aen.envs.cooperative")]
    assert layer_of("sb3_aen.deploy.cli") == "deploy.cli" and layer_of("sb3_aen.deploy.safety") == "deploy"


# -- lazy imports ---------------------------------------------------------------------------------------------
# An import inside a function must say why it is there (an optional or heavy dependency, a cycle...): on its own
# line or on a comment line above it (or above the block of imports it opens). The command-line modules say it once
# in their docstring instead (subcommand imports are lazy to keep `--help` fast).
CLI_MODULES = {"sb3_aen.cli", "sb3_aen.deploy.cli", "sb3_aen.zoo.cli", "sb3_aen.demo"}


def unexplained_lazy_imports(source: str) -> list[int]:
    """Lines of the in-function imports of ``source`` that give no reason (no comment on them or above them)."""
    lines = source.splitlines()
    tree = ast.parse(source)
    commented = set(_comments(source))

    def has_comment(first: int, last: int) -> bool:
        return any(line in commented for line in range(first, last + 1))

    def comment_line(lineno: int) -> bool:
        return 1 <= lineno <= len(lines) and lines[lineno - 1].strip().startswith("#")

    bad = []
    for func in ast.walk(tree):
        if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for body in _bodies(func):
            block_start = None  # first line of the run of consecutive imports this one belongs to
            previous_end = None
            for stmt in body:
                if not isinstance(stmt, (ast.Import, ast.ImportFrom)):
                    block_start = None
                    continue
                if block_start is None or previous_end is None or stmt.lineno != previous_end + 1:
                    block_start = stmt.lineno
                previous_end = stmt.end_lineno
                if not (has_comment(stmt.lineno, stmt.end_lineno) or comment_line(block_start - 1)):
                    bad.append(stmt.lineno)
    return sorted(set(bad))


def _bodies(func: ast.AST) -> list[list[ast.stmt]]:
    """Every statement list inside ``func`` (its body, the branches of its ifs, trys, withs, loops...)."""
    out = []
    for node in ast.walk(func):
        for name in ("body", "orelse", "finalbody", "handlers"):
            value = getattr(node, name, None)
            if isinstance(value, list) and value and isinstance(value[0], ast.stmt):
                out.append(value)
        if isinstance(node, ast.ExceptHandler):
            out.append(node.body)
    return out


def _comments(source: str) -> list[int]:
    import io
    import tokenize

    return [t.start[0] for t in tokenize.generate_tokens(io.StringIO(source).readline) if t.type == tokenize.COMMENT]


def test_every_lazy_import_says_why():
    bad = []
    for path in _sources():
        module = module_name(path)
        source = path.read_text()
        if module in CLI_MODULES:
            doc = ast.get_docstring(ast.parse(source)) or ""
            assert "lazy" in doc or "inside the functions" in doc, f"{module}: say in the docstring that imports are lazy"
            continue
        bad += [f"{path.relative_to(PACKAGE.parent)}:{line}" for line in unexplained_lazy_imports(source)]
    assert not bad, (
        "imports inside functions without a reason: move them to the top of the module, or say why on the line "
        f"(# heavy: torch / # optional: onnx / # cycle: X imports this module): {bad}"
    )


def test_the_lazy_import_checker_sees_a_bare_import():
    source = (
        "import os\n"
        "def f():\n"
        "    import json\n"  # 3: no reason
        "    import onnx  # optional: onnx\n"
        "    # heavy: torch\n"
        "    import torch\n"
        "    from torch import nn\n"  # same block as the commented one above
        "\n"
        "    x = 1\n"
        "    import yaml\n"  # 10: a new block, no reason
        "    if x:\n"
        "        import csv\n"  # 12: nested, no reason
        "    try:\n"
        "        import ray  # optional: ray\n"
        "    except ImportError:\n"
        "        import pickle\n"  # 16
        "    return json, onnx, torch, nn, yaml\n"
    )
    assert unexplained_lazy_imports(source) == [3, 10, 12, 16]


@pytest.mark.parametrize("module", ["sb3_aen.registry", "sb3_aen.workflows", "sb3_aen.deploy"])
def test_light_modules_import_no_torch(module):
    """The registry table, ``import sb3_aen.workflows`` and the robot-side controller stay cheap to import."""
    import subprocess
    import sys

    code = f"import sys, {module}; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"


# -- module names ---------------------------------------------------------------------------------------------
# A file name says what the module holds, so one name is shared only by modules of one kind with one role in each
# package: the package itself, its ``python -m`` entry, its command line, an algorithm package's SB3 policies (as in
# SB3). Anything else (a ``helpers.py`` in two layers) is two things under one name: name each for what it holds.
SHARED_MODULE_NAMES = {"__init__.py", "__main__.py", "cli.py", "policies.py"}


def duplicate_module_names(paths: list[Path]) -> dict[str, list[str]]:
    """File names used by more than one module under ``sb3_aen`` and not in :data:`SHARED_MODULE_NAMES`."""
    where: dict[str, list[str]] = {}
    for path in paths:
        where.setdefault(path.name, []).append(str(path.relative_to(PACKAGE.parent)))
    return {name: found for name, found in sorted(where.items()) if len(found) > 1 and name not in SHARED_MODULE_NAMES}


def test_no_two_modules_share_a_name():
    dups = duplicate_module_names(_sources())
    assert not dups, f"modules of different kinds under one file name: rename them for what they hold: {dups}"


def test_the_name_checker_sees_a_duplicate():
    paths = [PACKAGE / "cli.py", PACKAGE / "zoo" / "cli.py", PACKAGE / "envs" / "helpers.py", PACKAGE / "zoo" / "helpers.py"]
    assert duplicate_module_names(paths) == {"helpers.py": ["sb3_aen/envs/helpers.py", "sb3_aen/zoo/helpers.py"]}


# The module names of sb3-aen 0.1 that its zips still pickle live in one place, sb3_aen/aen_td3/_legacy_names.py,
# for unpickling only: no code imports through them, and no module replaces itself in sys.modules.
LEGACY_PLACE = PACKAGE / "aen_td3" / "_legacy_names.py"
ROOT = PACKAGE.parent


def _legacy_modules() -> dict[str, str]:
    from sb3_aen.aen_td3._legacy_names import LEGACY_MODULES

    return LEGACY_MODULES


def legacy_imports(paths: list[Path]) -> list[str]:
    """``path:line`` of every import of a legacy module name (or from it) in ``paths``."""
    legacy = set(_legacy_modules())
    bad = []
    for path in paths:
        tree = ast.parse(path.read_text())
        name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
        for target, line in imported_modules(tree):
            if target in legacy:
                bad.append(f"{name}:{line} imports {target}")
        for node in ast.walk(tree):  # from sb3_aen.aen_td3 import buffers
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                bad += [f"{name}:{node.lineno} imports {node.module}.{a.name}" for a in node.names
                        if f"{node.module}.{a.name}" in legacy]
    return bad


def _python_files() -> list[Path]:
    found = (p for d in ("sb3_aen", "tests", "benchmarks", "examples") for p in (ROOT / d).rglob("*.py"))
    return sorted(p for p in found if p != LEGACY_PLACE)


def test_nothing_imports_the_legacy_module_names():
    bad = legacy_imports(_python_files())
    assert not bad, f"import the current modules ({_legacy_modules()}), not the names kept for old zips: {bad}"


def test_the_legacy_checker_sees_an_import(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("from sb3_aen.aen_td3.buffers import AENReplayBuffer\nfrom sb3_aen.aen_td3 import layout\n")
    assert [b.split(":", 1)[1] for b in legacy_imports([source])] == [
        "1 imports sb3_aen.aen_td3.buffers", "2 imports sb3_aen.aen_td3.layout"]


def test_the_legacy_names_are_the_current_modules():
    """What an old zip's pickle names resolves to the current class (``replay_buffer_class`` of sb3-aen 0.1)."""
    import importlib
    import pickle

    for old, new in _legacy_modules().items():
        assert old.rsplit(".", 1)[1] + ".py" not in {p.name for p in (PACKAGE / "aen_td3").iterdir()}, old
        assert importlib.import_module(old) is importlib.import_module(new)
    from sb3_aen.common.buffers import AENReplayBuffer

    old_pickle = pickle.dumps(AENReplayBuffer, protocol=0).replace(b"sb3_aen.common.buffers", b"sb3_aen.aen_td3.buffers")
    assert b"sb3_aen.aen_td3.buffers" in old_pickle and pickle.loads(old_pickle) is AENReplayBuffer


def test_no_module_replaces_itself_in_sys_modules():
    bad = [str(p.relative_to(ROOT)) for p in _sources() if "sys.modules[__name__]" in p.read_text()]
    assert not bad, f"a module that replaces itself is a hidden alias: keep old names in {LEGACY_PLACE.name}: {bad}"


# -- issue 41 item 1: one gradient step per family -----------------------------------------------------------------
LOSS_ARITHMETIC = ("mse_loss", "quantile_huber_loss", "actor_objective", "q1_forward", "_truncated", ".clamp(")


def _restated_losses(source: str) -> list[str]:
    return [word for word in LOSS_ARITHMETIC if word in source]


def test_the_compiled_steps_restate_no_loss():
    """The compiled programs run the learners' own loss methods (common/gradient_step.py's steps): a loss written
    into them again would be a second copy that an edit of the eager one silently leaves behind."""
    for name in ("compiled_update.py", "compiled_sac_update.py", "gradient_step.py"):
        source = (PACKAGE / "common" / name).read_text()
        assert _restated_losses(source) == [], name


def test_the_restated_loss_checker_sees_one():
    assert _restated_losses("loss = F.mse_loss(q, y)\nnext_a = (a + noise).clamp(-1, 1)") == ["mse_loss", ".clamp("]

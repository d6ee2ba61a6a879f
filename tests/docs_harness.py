"""Extract the shell and Python blocks of the markdown docs and run them as a reader would (``tests/test_docs.py``).

A block is a fenced ```` ```bash ```` / ``sh`` / ``shell`` / ``console`` (shell) or ```` ```python ```` block. Lines of the
form ``<!-- docs-test: ... -->`` directly above its fence (no blank line between; several may stack) say how the test
runs it; they are HTML comments, so the rendered page shows the real command and only the test sees the rest:

``<!-- docs-test: illustrative -->``
    not run (optional free text after the word says why). Its syntax is still checked (``bash -n``, ``compile``).
``<!-- docs-test: slow -->``
    run only by the ``slow`` variant of the file's test (``pytest -m slow``).
``<!-- docs-test: replace "OLD" "NEW" ["OLD2" "NEW2" ...] -->``
    run the block with every ``OLD`` replaced by ``NEW`` (tiny budgets: ``"--timesteps 200000" "--timesteps 40"``).
    Each ``OLD`` must occur in the block, so a doc edit that drops it is an error, not a silent full-size run.
``<!-- docs-test: env KEY=VALUE ... -->``
    extra environment variables for the block.
``<!-- docs-test: timeout SECONDS -->``
    the block's limit (default :data:`DEFAULT_TIMEOUT`).
``<!-- docs-test: before`` ... ``-->`` and ``<!-- docs-test: after`` ... ``-->``
    hidden lines (in the block's language) run before / after it in the same script: set-up a fragment needs
    (a ``model`` for a snippet that continues one), or a check of what it wrote.

Anything else after ``docs-test:`` is an error, as is a directive that is not directly above a fence.

How blocks run: the blocks of one markdown file run in order in one scratch folder (a copy of the checkout without
the package and tests, with ``.venv`` linking to the test's virtual environment), because a later block reads what an
earlier one wrote (train, then evaluate the run folder). Shell blocks are ``bash`` scripts with ``set -eo pipefail``;
the exported variables and working directory at the end of a shell block carry into the next, like one terminal
session (so ``source .venv/bin/activate`` in the first block holds for the page). ``PATH`` starts *without* the
virtual environment's ``bin``: a page that calls ``sb3-aen`` without the README's ``.venv/bin/`` or an activation
fails, as it would for a reader after ``make install``. Python blocks run as script files with the test's
interpreter (the venv's), in the same folder. ``console`` blocks run their ``$ `` lines; other lines are output.
"""

from __future__ import annotations

import os
import re
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHELL_LANGS = frozenset({"bash", "sh", "shell", "console"})
PYTHON_LANGS = frozenset({"python", "py"})
DEFAULT_TIMEOUT = 600.0
# The scratch checkout: everything at the top level but these (the package is imported from its installed location;
# writing into a copy of it would shadow it for `python -m`).
SCRATCH_EXCLUDE = frozenset({
    ".git", ".venv", "sb3_aen", "tests", "runs", "demo_out", ".numba_cache", ".pytest_cache", ".hypothesis",
    ".ruff_cache", ".mypy_cache", "MUJOCO_LOG.TXT", "build", "dist",
})

_FENCE = re.compile(r"^(?P<indent> *)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*)$")
_DIRECTIVE_START = re.compile(r"^\s*<!--\s*docs-test:(?P<rest>.*)$")


class DocsTestError(ValueError):
    """A malformed directive or fence in a markdown file."""


class BlockFailed(AssertionError):
    """A block exited with an error (or ran past its timeout)."""


@dataclass
class Block:
    path: str  # relative to the root, e.g. "docs/cli.md"
    line: int  # 1-based line of the opening fence
    lang: str
    body: str
    illustrative: bool = False
    slow: bool = False
    replacements: list[tuple[str, str]] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)
    before: str = ""
    after: str = ""
    timeout: float = DEFAULT_TIMEOUT

    @property
    def id(self) -> str:
        return f"{self.path}:L{self.line}"

    @property
    def kind(self) -> str:
        return "python" if self.lang in PYTHON_LANGS else "shell"

    def code(self) -> str:
        """The block as the test runs it: replacements applied, ``console`` prompts turned into commands."""
        text = self.body
        for old, new in self.replacements:
            text = text.replace(old, new)
        if self.lang == "console":
            text = console_commands(text)
        return text


def console_commands(text: str) -> str:
    """The ``$ `` lines of a console transcript (with their ``\\`` continuation lines); the rest is output."""
    out: list[str] = []
    continuing = False
    for line in text.splitlines():
        if continuing:
            out.append(line)
        elif line.startswith("$ "):
            out.append(line[2:])
        else:
            continue
        continuing = line.rstrip().endswith("\\")
    return "\n".join(out) + "\n"


def _replace(block: Block, args: str, where: str) -> None:
    parts = shlex.split(args)
    if not parts or len(parts) % 2:
        raise DocsTestError(f"{where}: replace needs pairs of quoted strings, got {args!r}")
    for old, new in zip(parts[::2], parts[1::2]):
        if not old or old not in block.body:
            raise DocsTestError(f"{where}: replace {old!r}: not in the block at {block.id}")
        block.replacements.append((old, new))


def _env(block: Block, args: str, where: str) -> None:
    for item in shlex.split(args):
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise DocsTestError(f"{where}: env needs KEY=VALUE items, got {item!r}")
        block.env[key] = value


def _timeout(block: Block, args: str, where: str) -> None:
    try:
        block.timeout = float(args)
    except ValueError:
        raise DocsTestError(f"{where}: timeout needs a number of seconds, got {args!r}") from None


_DIRECTIVES = {
    "illustrative": lambda block, args, where: setattr(block, "illustrative", True),  # args: why, for the reader
    "slow": lambda block, args, where: setattr(block, "slow", True),
    "replace": _replace,
    "env": _env,
    "timeout": _timeout,
    "before": lambda block, args, where: setattr(block, "before", block.before + args),
    "after": lambda block, args, where: setattr(block, "after", block.after + args),
}


def _read_directive(lines: list[str], i: int, rel: str) -> tuple[tuple[int, str, str], int]:
    """The directive starting at ``lines[i]``: ((line, name, args), index of the line after it)."""
    first, text = i, [_DIRECTIVE_START.match(lines[i]).group("rest")]
    while "-->" not in text[-1]:
        i += 1
        if i >= len(lines):
            raise DocsTestError(f"{rel}:L{first + 1}: unterminated docs-test directive")
        text.append(lines[i])
    last, end = text[-1], text[-1].index("-->")
    if last[end + 3:].strip():
        raise DocsTestError(f"{rel}:L{i + 1}: text after the end of a docs-test directive")
    text[-1] = last[:end]
    name, _, args = text[0].strip().partition(" ")
    if len(text) > 1:  # before / after: the hidden lines follow the directive's name
        if args.strip():
            raise DocsTestError(f"{rel}:L{first + 1}: put the lines of a multi-line directive below its name")
        args = "\n".join(text[1:]).rstrip() + "\n"
    if name not in _DIRECTIVES:
        raise DocsTestError(f"{rel}:L{first + 1}: unknown docs-test directive {name!r}")
    i += 1
    if i >= len(lines) or not (_DIRECTIVE_START.match(lines[i]) or _FENCE.match(lines[i])):
        raise DocsTestError(f"{rel}:L{first + 1}: a docs-test directive must be directly above a fence "
                            "(or another directive)")
    return (first + 1, name, args.strip() if len(text) == 1 else args), i


def _read_fence(lines: list[str], i: int, rel: str) -> tuple[Block, int]:
    """The fenced block opening at ``lines[i]`` (its body de-indented by the fence's indent), and the line after it."""
    fence = _FENCE.match(lines[i])
    indent, marker = len(fence.group("indent")), fence.group("fence")
    info = fence.group("info").strip()
    body: list[str] = []
    for j in range(i + 1, len(lines)):
        text = lines[j]
        close = text.strip()
        if close.startswith(marker) and not close.strip(marker[0]):
            lang = info.split()[0].lower() if info else ""
            return Block(rel, i + 1, lang, "\n".join(body) + "\n"), j + 1
        body.append(text[min(indent, len(text) - len(text.lstrip(" "))):])
    raise DocsTestError(f"{rel}:L{i + 1}: unclosed code fence")


def parse_markdown(path: Path, root: Path = ROOT) -> list[Block]:
    """Every fenced block of ``path`` with a shell or Python info string, directives applied."""
    rel = path.relative_to(root).as_posix() if path.is_absolute() and path.is_relative_to(root) else str(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks: list[Block] = []
    pending: list[tuple[int, str, str]] = []  # (line, name, args) of the directives above the next fence
    i = 0
    while i < len(lines):
        if _DIRECTIVE_START.match(lines[i]):
            directive, i = _read_directive(lines, i, rel)
            pending.append(directive)
        elif _FENCE.match(lines[i]):
            block, i = _read_fence(lines, i, rel)
            collected = block.lang in SHELL_LANGS or block.lang in PYTHON_LANGS
            for line, name, args in pending:
                if not collected and name != "illustrative":
                    raise DocsTestError(f"{rel}:L{line}: docs-test directive above a {block.lang or 'plain'!r} block, "
                                        "which is never run")
                _DIRECTIVES[name](block, args, f"{rel}:L{line}")
            pending = []
            if collected:
                blocks.append(block)
        else:
            i += 1
    return blocks


def doc_files(root: Path = ROOT) -> list[Path]:
    """README.md and docs/*.md (not docs/results/**: records of measurements, see tests/test_docs.py)."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


# -- running ---------------------------------------------------------------------------------------------------------
def _venv_bins() -> set[str]:
    bins = {str(Path(sys.prefix) / "bin"), str(Path(sys.executable).parent)}
    if os.environ.get("VIRTUAL_ENV"):
        bins.add(str(Path(os.environ["VIRTUAL_ENV"]) / "bin"))
    return {os.path.realpath(b) for b in bins}


def reader_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a reader's fresh shell: ours, minus the virtual environment on ``PATH``."""
    env = dict(os.environ)
    venv_bins = _venv_bins()
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and os.path.realpath(p) not in venv_bins)
    env.pop("VIRTUAL_ENV", None)
    env.pop("PYTHONHOME", None)
    env.setdefault("MUJOCO_GL", "osmesa")
    env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    env["OMP_NUM_THREADS"] = "1"  # several docs tests share the CI machine's two cores
    env.update(extra or {})
    return env


def make_scratch(dest: Path, root: Path = ROOT) -> Path:
    """A copy of the checkout (top-level entries but :data:`SCRATCH_EXCLUDE`) with ``.venv`` linking to ours."""
    dest.mkdir(parents=True, exist_ok=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for entry in sorted(root.iterdir()):
        if entry.name in SCRATCH_EXCLUDE or entry.name.endswith(".egg-info"):
            continue
        target = dest / entry.name
        if entry.is_dir():
            shutil.copytree(entry, target, ignore=ignore, symlinks=True)
        else:
            shutil.copy2(entry, target)
    (dest / ".venv").symlink_to(Path(sys.prefix), target_is_directory=True)
    return dest


_STATE_SAVE = """
{ export -p | grep -vE '^declare -x (PWD|OLDPWD|SHLVL|_)='; printf 'cd %q\\n' "$PWD"; } > "$DOCS_TEST_STATE"
"""


def block_script(block: Block) -> str:
    """The file the runner executes for ``block`` (shell: with the session state carried in and out)."""
    code = block.before + block.code() + block.after
    if block.kind == "python":
        return code
    return ('[ -f "$DOCS_TEST_STATE" ] && source "$DOCS_TEST_STATE"\n'
            f"set -eo pipefail\n# {block.id}\n{code}{_STATE_SAVE}")


def run_block(block: Block, cwd: Path, work: Path) -> tuple[float, float]:
    """Run one block in ``cwd`` (scripts and logs under ``work``); raise :class:`BlockFailed` on error.

    Returns the wall-clock seconds and the CPU seconds of its processes (what a loaded machine does not inflate).
    """
    work.mkdir(parents=True, exist_ok=True)
    stem = f"L{block.line}"
    script = work / (f"{stem}.py" if block.kind == "python" else f"{stem}.sh")
    script.write_text(block_script(block), encoding="utf-8")
    log = work / f"{stem}.log"
    cmd = [sys.executable, str(script)] if block.kind == "python" else ["bash", str(script)]
    env = reader_env({**block.env, "DOCS_TEST_STATE": str(work / "state.sh")})
    t0, cpu0 = time.monotonic(), _children_cpu()
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            rc = proc.wait(timeout=block.timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            rc = None
        finally:
            try:  # background jobs a block left behind (`cmd &` without `wait`)
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    seconds, cpu = time.monotonic() - t0, _children_cpu() - cpu0
    if rc != 0:
        tail = log.read_text(encoding="utf-8", errors="replace")[-4000:]
        what = f"ran past its {block.timeout:.0f} s timeout" if rc is None else f"exited with status {rc}"
        raise BlockFailed(f"{block.id} ({block.lang}) {what} after {seconds:.1f} s\n"
                          f"--- as run (in {cwd}) ---\n{block.before}{block.code()}{block.after}"
                          f"--- output (last 4000 characters) ---\n{tail}")
    return seconds, cpu


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_blocks(blocks: list[Block], cwd: Path, work: Path) -> list[tuple[str, float, float]]:
    """Run ``blocks`` in order in ``cwd``, stopping at the first failure; (id, wall s, CPU s of its processes) each."""
    timings = []
    for block in blocks:
        wall, cpu = run_block(block, cwd, work)
        print(f"{block.id}: {wall:.1f} s, {cpu:.1f} s CPU", flush=True)  # pytest shows it with a failure, or with -s
        timings.append((block.id, wall, cpu))
    return timings


def check_syntax(block: Block) -> None:
    """``compile`` a Python block, ``bash -n`` a shell block (as run, or as shown for an illustrative one)."""
    code = block.body if block.illustrative else block.before + block.code() + block.after
    if block.illustrative and block.lang == "console":
        code = console_commands(code)
    if block.kind == "python":
        compile(code, block.id, "exec")
        return
    proc = subprocess.run(["bash", "-n"], input=code, capture_output=True, text=True, timeout=30)
    if proc.returncode:
        raise BlockFailed(f"{block.id}: bash -n: {proc.stderr.strip()}")

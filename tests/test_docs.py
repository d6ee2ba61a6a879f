"""Every command and snippet in the docs runs as written (issue 19).

The shell (```` ```bash ````, ``sh``, ``shell``, ``console``) and Python blocks of README.md and docs/*.md are
extracted and run; ``tests/docs_harness.py`` has the directive syntax (``<!-- docs-test: ... -->`` above a fence)
and how a block runs. Why this shape:

- **One test per markdown file, its blocks in order in one scratch checkout.** Pages are written as a session: a
  block evaluates the run folder an earlier one trained. Tests per block would need that order and one folder
  across pytest-xdist workers (CI runs ``-n 2``), or would retrain every predecessor. A failure names the block
  (``docs/cli.md:L15``), shows it as run and the end of its output. Per-block ids exist too, for the cheap syntax
  check (``test_block_syntax[docs/cli.md:L15]``), which also covers illustrative blocks.
- **Tiny budgets live in the markdown, next to the block** (``<!-- docs-test: replace "--timesteps 200000"
  "--timesteps 40" -->``), not in library code or an environment variable the CLI would have to honour: the page
  shows the real command, the hidden comment says exactly what the test runs instead, and a ``replace`` whose text
  left the block is an error, so a budget cannot silently grow back to full size.
- **No virtual environment on PATH**: a command has to work after the README's ``make install`` exactly as the page
  writes it (``.venv/bin/sb3-aen``, or after the page's ``source .venv/bin/activate``).
- **Illustrative is explicit** (``<!-- docs-test: illustrative -->``): set-up that installs (``make``, ``pip``),
  servers (``tensorboard``), hardware (UR arms), databases and multi-hour studies. Every other block runs.
- **Cost**: the default run (the README's workflow and Python API, and each page's Python snippets and cheap
  commands, at tiny budgets) takes about two minutes of CPU on one core. Blocks that repeat what another page
  already runs, or that need minutes even when shrunk (rl-zoo3, demos, deploy replays, benchmarks), are ``slow``:
  ``pytest -m slow`` (``make test-all``) runs a second test per page with all of its blocks.

docs/results/** is not collected: those pages record how a measurement was made (the probe or study command at its
real budget, often hours, some pinned to an earlier commit), next to its table; the commands a reader runs are on
the pages above, which link to them.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from tests.docs_harness import (
    ROOT,
    Block,
    BlockFailed,
    DocsTestError,
    block_script,
    check_syntax,
    doc_files,
    make_scratch,
    parse_markdown,
    reader_env,
    run_blocks,
)

DOCS = doc_files()


def _parsed() -> tuple[dict[str, list[Block]], dict[str, str]]:
    blocks, errors = {}, {}
    for path in DOCS:
        rel = path.relative_to(ROOT).as_posix()
        try:
            blocks[rel] = parse_markdown(path)
        except DocsTestError as exc:  # reported by test_directives_parse, not as a collection error
            blocks[rel], errors[rel] = [], str(exc)
    return blocks, errors


BLOCKS, PARSE_ERRORS = _parsed()
ALL_BLOCKS = [b for blocks in BLOCKS.values() for b in blocks]
FAST_FILES = [rel for rel, blocks in BLOCKS.items() if any(not b.illustrative and not b.slow for b in blocks)]
SLOW_FILES = [rel for rel, blocks in BLOCKS.items() if any(not b.illustrative and b.slow for b in blocks)]


def _run_page(rel: str, tmp_path: Path, include_slow: bool) -> None:
    if rel in PARSE_ERRORS:
        pytest.fail(PARSE_ERRORS[rel])
    blocks = [b for b in BLOCKS[rel] if not b.illustrative and (include_slow or not b.slow)]
    scratch = make_scratch(tmp_path / "checkout")
    run_blocks(blocks, scratch, tmp_path / "blocks")


@pytest.mark.parametrize("rel", [p.relative_to(ROOT).as_posix() for p in DOCS])
def test_directives_parse(rel):
    assert rel not in PARSE_ERRORS, PARSE_ERRORS[rel]


@pytest.mark.parametrize("block", ALL_BLOCKS, ids=[b.id for b in ALL_BLOCKS])
def test_block_syntax(block):
    check_syntax(block)


@pytest.mark.parametrize("rel", FAST_FILES)
def test_page_runs(rel, tmp_path):
    _run_page(rel, tmp_path, include_slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("rel", SLOW_FILES)
def test_page_runs_with_its_slow_blocks(rel, tmp_path):
    _run_page(rel, tmp_path, include_slow=True)


# -- the harness itself ------------------------------------------------------------------------------------------------
def _page(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "page.md"
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def _run(tmp_path: Path, text: str, include_slow: bool = False) -> list[tuple[str, float, float]]:
    blocks = [b for b in parse_markdown(_page(tmp_path, text), tmp_path) if not b.illustrative
              and (include_slow or not b.slow)]
    (tmp_path / "cwd").mkdir(exist_ok=True)
    return run_blocks(blocks, tmp_path / "cwd", tmp_path / "work")


def test_a_failing_shell_command_turns_the_page_red_and_names_its_block(tmp_path):
    page = """\
    # A page

    ```bash
    echo fine
    ```

    ```bash
    true
    ls no-such-file-here   # the broken command
    echo never reached > reached.txt
    ```
    """
    with pytest.raises(BlockFailed, match=r"page\.md:L7 \(bash\) exited with status 2") as info:
        _run(tmp_path, page)
    assert "no-such-file-here" in str(info.value)  # the command as run and its output
    assert not (tmp_path / "cwd" / "reached.txt").exists()  # bash -e: stops at the first failing command


def test_a_failing_python_snippet_turns_the_page_red(tmp_path):
    page = """\
    ```python
    from sb3_aen import NoSuchThing
    ```
    """
    with pytest.raises(BlockFailed, match=r"page\.md:L1 \(python\)") as info:
        _run(tmp_path, page)
    assert "ImportError" in str(info.value)


def test_a_failing_pipeline_and_a_timeout_fail(tmp_path):
    with pytest.raises(BlockFailed, match="status 1"):
        _run(tmp_path, "```sh\nfalse | cat\n```\n")
    with pytest.raises(BlockFailed, match="timeout"):
        _run(tmp_path, "<!-- docs-test: timeout 1 -->\n```sh\nsleep 30\n```\n")


def test_blocks_of_a_page_share_a_folder_and_a_shell_session_in_order(tmp_path):
    page = """\
    ```bash
    mkdir -p sub && echo 42 > sub/answer.txt
    export ANSWER_FROM_BLOCK_1=$(cat sub/answer.txt)
    cd sub
    ```
    ```console
    $ test "$ANSWER_FROM_BLOCK_1" = 42 && test -f answer.txt \\
        && echo continued
    continued
    ```
    ```python
    from pathlib import Path
    assert Path("sub/answer.txt").read_text() == "42\\n"
    ```
    """
    assert [block_id for block_id, *_ in _run(tmp_path, page)] == ["page.md:L1", "page.md:L6", "page.md:L11"]


def test_illustrative_and_slow_blocks_are_skipped_and_directives_apply(tmp_path):
    page = """\
    <!-- docs-test: illustrative (a server that never returns) -->
    ```bash
    exit 1
    ```

    <!-- docs-test: slow -->
    ```bash
    touch slow-ran
    ```

    <!-- docs-test: replace "--timesteps 150000" "--timesteps 3" "RUNS" "tiny" -->
    <!-- docs-test: env GREETING="hello world" -->
    <!-- docs-test: before
    mkdir -p tiny
    -->
    <!-- docs-test: after
    test "$(cat tiny/budget)" = "--timesteps 3" && test "$GREETING" = "hello world"
    -->
    ```bash
    echo "--timesteps 150000" > RUNS/budget
    ```
    """
    blocks = parse_markdown(_page(tmp_path, page), tmp_path)
    assert [(b.line, b.illustrative, b.slow) for b in blocks] == [(2, True, False), (7, False, True), (19, False, False)]
    assert blocks[2].code() == 'echo "--timesteps 3" > tiny/budget\n'
    assert blocks[2].body == 'echo "--timesteps 150000" > RUNS/budget\n'  # what the page shows
    _run(tmp_path, page)
    assert not (tmp_path / "cwd" / "slow-ran").exists()
    _run(tmp_path, page, include_slow=True)
    assert (tmp_path / "cwd" / "slow-ran").exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ("<!-- docs-test: illustrative -->\n\n```bash\nls\n```\n", "directly above a fence"),
        ("<!-- docs-test: ilustrative -->\n```bash\nls\n```\n", "unknown docs-test directive 'ilustrative'"),
        ('<!-- docs-test: replace "--timesteps 9" "--timesteps 1" -->\n```bash\nls\n```\n', "not in the block"),
        ('<!-- docs-test: replace "ls" -->\n```bash\nls\n```\n', "pairs of quoted strings"),
        ("<!-- docs-test: env 1X=2 -->\n```bash\nls\n```\n", "KEY=VALUE"),
        ("<!-- docs-test: slow -->\n```json\n{}\n```\n", "never run"),
        ("```bash\nls\n", "unclosed code fence"),
        ("<!-- docs-test: before\nls\n", "unterminated"),
    ],
)
def test_malformed_directives_are_errors(tmp_path, text, message):
    with pytest.raises(DocsTestError, match=message):
        parse_markdown(_page(tmp_path, text), tmp_path)


def test_syntax_check_catches_a_broken_block_even_when_illustrative(tmp_path):
    page = "<!-- docs-test: illustrative -->\n```bash\nif true; then echo\n```\n```python\ndef f(:\n```\n"
    shell, python = parse_markdown(_page(tmp_path, page), tmp_path)
    with pytest.raises(BlockFailed, match="bash -n"):
        check_syntax(shell)
    with pytest.raises(SyntaxError):
        check_syntax(python)


def test_a_reader_starts_without_the_virtual_environment_on_path(tmp_path):
    env = reader_env()
    assert "sb3-aen" not in " ".join(
        str(p) for d in env["PATH"].split(":") if d for p in Path(d).glob("sb3-aen*")
    ), "the venv's bin is still on PATH: a page calling bare `sb3-aen` would pass"
    scratch = make_scratch(tmp_path / "checkout")
    assert (scratch / ".venv" / "bin" / "sb3-aen").exists()  # what README's `.venv/bin/sb3-aen` finds
    assert (scratch / "checkpoints").is_dir() and not (scratch / "sb3_aen").exists()
    assert "set -eo pipefail" in block_script(Block("p.md", 1, "bash", "ls\n"))

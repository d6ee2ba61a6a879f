#!/usr/bin/env bash
# What a pip user gets (issue 39), run by `make test` after the test suite: build the sdist and the wheel, install
# the wheel into a fresh virtual environment in a temporary folder outside the checkout (the pinned CPU torch first,
# as the README's pip section says), and run there
#   1. `sb3-aen demo --quick` (it must find the shipped teams inside the package, not in a checkout);
#   2. the README's "Python API" snippet, as written but for its training budget (50k -> 100 steps);
#   3. `sb3-aen evaluate pretrained:aen_td3 --physics reference` to the README's numbers (lifts, 1.399 m);
#   4. tests of the unpacked sdist (its helpers, data and shipped checkpoints must be in it).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
py=${PY:-$here/.venv/bin/python}
work=$(mktemp -d "${TMPDIR:-/tmp}/sb3_aen_outside.XXXXXX")
trap 'rm -rf "$work"' EXIT
export MUJOCO_GL=${MUJOCO_GL:-osmesa} PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-osmesa} NUMBA_CACHE_DIR="$work/numba_cache"
step() { echo "== outside the checkout ($work): $*"; }

step "build the sdist and the wheel"
"$py" -m build --sdist --wheel --outdir "$work/dist" "$here" >"$work/build.log" 2>&1 || { tail -40 "$work/build.log"; exit 1; }
wheel=$(ls "$work"/dist/*.whl)
sdist=$(ls "$work"/dist/*.tar.gz)

step "a fresh venv: the CPU torch first, then the wheel with its export extra"
"$py" -m venv "$work/venv"   # the same interpreter as the checkout's venv, none of its packages
pip() { "$work/venv/bin/pip" "$@" 2> >(grep -v "^WARNING: Location" >&2); }  # this machine's find-links chatter
pip install -q --upgrade pip
pip install -q torch==2.13.0
pip install -q "$wheel[export]" pytest
bin="$work/venv/bin"
cd "$work"
"$bin/python" -c "import sb3_aen, sys; assert sb3_aen.__file__.startswith('$work/venv'), sb3_aen.__file__"

step "1. sb3-aen demo --quick"
"$bin/sb3-aen" demo --quick --out demo_out >demo.log 2>&1 || { tail -40 demo.log; exit 1; }
grep -q "shipped checkpoints: td3 (.*pretrained/td3), aen_td3 (.*pretrained/aen_td3)" demo.log \
  || { echo "the demo did not find the shipped teams inside the package:"; grep -i shipped demo.log; exit 1; }

step "2. the README's Python API snippet"
"$bin/python" - "$here/README.md" >snippet.py <<'PY'
import re, sys
text = open(sys.argv[1], encoding="utf-8").read()
section = text[text.index("## Python API"):]
code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
assert "team.learn(50_000, " in code, "the snippet's training call changed: update .ci/outside_checkout.sh"
print(code.replace("team.learn(50_000, ", "team.learn(100, "))
PY
"$bin/python" snippet.py >snippet.log 2>&1 || { tail -40 snippet.log; exit 1; }
test -f runs/team/manifest.json

step "3. sb3-aen evaluate pretrained:aen_td3 --physics reference"
"$bin/sb3-aen" evaluate pretrained:aen_td3 --physics reference --json eval.json
"$bin/python" -c "
import json; r = json.load(open('eval.json'))
assert r['successes'] == 1 and abs(r['final_height'] - 1.399) < 0.002, r"

step "4. tests of the unpacked sdist"
tar xzf "$sdist"
cd "$(basename "$sdist" .tar.gz)"
"$bin/python" -m pytest -q -p no:cacheprovider tests/test_pretrained.py tests/test_actor_average.py \
  "tests/test_recipe.py::test_preset_overrides_and_refusals"
step "all passed"

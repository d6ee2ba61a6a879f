# Set-up and entry points. `make demo` and `make test` work on a fresh machine (Python 3.11, Debian).
# torch==2.13.0 resolves to the CPU build on our machines (pip's find-links carry it); elsewhere add
# PIP_EXTRA_INDEX_URL pointing at PyTorch's CPU wheel index before `make`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# numba (robosuite) caches compiled code next to the package unless told otherwise
export NUMBA_CACHE_DIR ?= $(CURDIR)/.numba_cache
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: install system-deps demo test test-package test-all bench lint clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# Offscreen rendering on CPU needs Debian's OSMesa; skipped where it is present or apt is missing.
system-deps:
	@if ! ldconfig -p | grep -q libOSMesa; then \
	  if command -v apt-get >/dev/null; then (apt-get update -qq && apt-get install -y -qq libosmesa6 >/dev/null) || echo "warning: could not install libosmesa6 (rendering tests will skip)"; \
	  else echo "warning: libOSMesa not found (rendering tests will skip)"; fi; fi

$(VENV)/.installed: setup.cfg pyproject.toml | $(BIN)/python
	# The pinned CPU build of torch first: a bare `torch` requirement can pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[test]"
	touch $@

install: system-deps $(VENV)/.installed

demo: install
	$(BIN)/sb3-aen demo --out demo_out

test: install
	$(BIN)/ruff check sb3_aen tests benchmarks examples
	# the type check of sb3_aen/ (setup.cfg's [mypy])
	$(BIN)/mypy
	# loadgroup: tests marked xdist_group (the Ray head of tests/test_cluster.py) run in one worker and share it
	$(BIN)/python -m pytest -q -m "not slow" -n 2 --dist loadgroup
	# the wheel in a fresh venv outside the checkout: the demo, the README's API snippet, pretrained teams, sdist tests
	PY=$(BIN)/python bash .ci/outside_checkout.sh

test-package: install
	PY=$(BIN)/python bash .ci/outside_checkout.sh

test-all: install
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

bench: install
	$(BIN)/python benchmarks/bench_update.py

lint: install
	$(BIN)/ruff check sb3_aen tests benchmarks examples
	$(BIN)/mypy

clean:
	rm -rf $(VENV) demo_out .pytest_cache .numba_cache .mypy_cache

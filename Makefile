# xrteach: `make run` serves the default simulated robot; `make test` runs every check.
# Both install what they need first (a .venv, the npm packages, the built headset page).

SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
# LIBERO (--robot libero) runs in its own venv and process: its robosuite needs mujoco < 4,
# ours (mink) mujoco 4. ~2 min and ~2.1 GB the first time (docs/libero.md).
LIBERO_VENV := .venv-libero
PY := $(VENV)/bin/python
BIN := $(VENV)/bin
# Every venv installs exactly what locks/*.txt pin, hashes checked, with uv (itself pinned and
# hashed in locks/uv.txt); `make lock` regenerates them (README "Developing").
UV := $(BIN)/uv
SYNC := $(UV) pip sync --quiet --require-hashes

# Offline machines: use the shared Menagerie copy when nothing else is configured.
# (Runtime code never assumes ../shared exists; users elsewhere get the package's own download.)
ifeq ($(origin MENAGERIE_ROOT), undefined)
  ifneq ($(wildcard ../shared/menagerie),)
    export MENAGERIE_ROOT := $(abspath ../shared/menagerie)
  endif
endif
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= $(MUJOCO_GL)

.PHONY: install run test test-fast lint typecheck pytest pytest-fast client-test browser-test bench soak clean \
  messages check-lerobot lock

install: $(VENV)/.installed $(LIBERO_VENV)/.installed node_modules/.installed static/app.js

$(UV): locks/uv.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps -r locks/uv.txt
	@touch $@

# The project (editable) and its test and dev tools: exactly locks/dev.txt, nothing else.
$(VENV)/.installed: pyproject.toml locks/dev.txt locks/build.txt $(UV)
	$(SYNC) --python $(PY) locks/dev.txt
	$(UV) pip install --quiet --python $(PY) --no-deps --build-constraints locks/build.txt -e .
	@touch $@

$(LIBERO_VENV)/.installed: locks/libero.txt $(UV)
	@test -x $(LIBERO_VENV)/bin/python || $(PYTHON) -m venv $(LIBERO_VENV)
	$(SYNC) --python $(LIBERO_VENV)/bin/python locks/libero.txt
	@touch $@

node_modules/.installed: package.json $(wildcard package-lock.json)
	@if [ -f package-lock.json ]; then npm ci --no-audit --no-fund; else npm install --no-audit --no-fund; fi
	@touch $@

static/app.js: node_modules/.installed $(shell find webxr_client -type f 2>/dev/null)
	npm run --silent build

run: install
	$(BIN)/xrteach serve $(ARGS)

lint: install
	$(BIN)/ruff check server retarget robots tests bench
	$(BIN)/ruff format --check server retarget robots tests bench

typecheck: install
	$(BIN)/mypy
	npm run --silent typecheck

# Two groups (docs/testing.md, tests/conftest.py): the modules checked to need no machine to
# themselves on two workers (pytest-xdist, each module on one worker, so its shared servers stay
# shared), then every other test alone.
PYTEST := $(BIN)/pytest -q
pytest: install
	$(PYTEST) -m parallel -n 2 --dist loadscope tests
	$(PYTEST) -m "not parallel" --durations=10 tests

# The inner loop while editing (≤ 90 s here): the same two groups, without the `slow` modules.
pytest-fast: install
	$(PYTEST) -m "parallel and not slow" -n 2 --dist loadscope tests
	$(PYTEST) -m "not parallel and not slow" tests

client-test: install
	npm test --silent

browser-test: install
	npm run --silent test:browser

test: lint typecheck client-test pytest browser-test

test-fast: lint client-test pytest-fast

bench: install
	$(PY) bench/run.py

# The JSON messages' one definition is server/messages.py: regenerate its JSON Schema and the page's
# TypeScript types from it (checked in; tests/test_messages.py fails when they drift).
messages: $(VENV)/.installed node_modules/.installed
	$(PY) -m server.messages --schema > webxr_client/messages.schema.json
	node webxr_client/gen_messages.mjs webxr_client/messages.schema.json

# The long soak (10 minutes at 90 Hz with a viewer and recording on); `make test` runs 20 s of it.
SOAK_S ?= 600
soak: install
	XRTEACH_SOAK_S=$(SOAK_S) $(BIN)/pytest -q tests/test_soak.py

# LeRobot itself loads and trains on our recordings (NOT part of `make test`: it needs torch).
# Its own venv outside the repo (Python >= 3.12 for lerobot 0.7; ~6 GB with torch), then two
# episodes recorded by scripted operators (LIBERO drawer, panda cube in the bowl), loaded with
# LeRobotDataset and `lerobot-train` ACT for LEROBOT_STEPS steps on CPU; the LIBERO one exported
# as HuggingFaceVLA/libero and merged by LeRobot with a dataset of that schema (docs/libero.md).
LEROBOT_VENV ?= ../lerobot-venv
LEROBOT_PYTHON ?= python3.12
LEROBOT_OUT ?= /tmp/xrteach-lerobot
LEROBOT_STEPS ?= 30
check-lerobot: install
	@test -x $(LEROBOT_VENV)/bin/lerobot-train || { $(LEROBOT_PYTHON) -m venv $(LEROBOT_VENV) && \
	  $(SYNC) --python $(LEROBOT_VENV)/bin/python locks/lerobot.txt; }
	$(PY) bench/lerobot_record.py $(LEROBOT_OUT)
	rm -rf $(LEROBOT_OUT)/libero-public
	$(PY) -m server.cli episodes export $(LEROBOT_OUT)/libero $(LEROBOT_OUT)/libero-public \
	  --as HuggingFaceVLA/libero
	$(LEROBOT_VENV)/bin/python bench/lerobot_check.py $(LEROBOT_OUT)/libero $(LEROBOT_OUT)/panda \
	  --merge-public $(LEROBOT_OUT)/libero-public --raw $(LEROBOT_OUT)/libero \
	  --public-info tests/data/huggingfacevla_libero_info.json \
	  --train $(LEROBOT_OUT)/libero --steps $(LEROBOT_STEPS) --json $(LEROBOT_OUT)/result.json $(ARGS)
	$(PY) -m server.cli episodes check $(LEROBOT_OUT)/merged-public

# Regenerate locks/*.txt from pyproject.toml and locks/*.in, keeping every pin that still fits;
# `make lock LOCK_ARGS=--upgrade` (or `--upgrade-package mypy`) moves to newer releases. Then
# `make install` and `make test`, and commit the locks with the change that needed them.
LOCK_PYTHON ?= 3.11
COMPILE = $(UV) pip compile --quiet --generate-hashes --custom-compile-command "make lock" $(LOCK_ARGS)
lock: $(UV)
	$(COMPILE) --python-version $(LOCK_PYTHON) pyproject.toml --extra test -o locks/dev.txt
	$(COMPILE) --python-version $(LOCK_PYTHON) locks/libero.in -o locks/libero.txt
	$(COMPILE) --python-version 3.12 locks/lerobot.in -o locks/lerobot.txt
	$(COMPILE) --python-version $(LOCK_PYTHON) locks/build.in -o locks/build.txt
	$(COMPILE) --python-version $(LOCK_PYTHON) locks/uv.in -o locks/uv.txt

clean:
	rm -rf $(VENV) $(LIBERO_VENV) node_modules static/app.js static/app.js.map .pytest_cache .mypy_cache .ruff_cache

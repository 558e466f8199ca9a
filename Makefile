# The two commands of the README: `make demo` (the main job) and `make test` (the test suite).
# Each one first runs scripts/setup.sh, which installs everything on a fresh machine and
# does nothing on a second run.
SHELL := /bin/bash
VENV := .venv
export HF_HUB_OFFLINE := 1
export HF_HOME := $(CURDIR)/.cache/huggingface
export MS_SKIP_ASSET_DOWNLOAD_PROMPT := 1
# MuJoCo (ALOHA tasks) renders headless through Mesa's EGL.
export MUJOCO_GL := egl

.PHONY: setup demo test test-slow bench benchmark-v1

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/failbench demo --out runs/demo

test: setup
	$(VENV)/bin/python -m pytest

test-slow: setup
	$(VENV)/bin/python -m pytest -m slow

bench: setup
	$(VENV)/bin/python -m pytest benchmarks --benchmark-only --benchmark-columns=min,median,max,rounds

# The published v1 benchmark (leaderboards/v1): train, collect, run, report, publish; resumable.
benchmark-v1: setup
	bash benchmarks/suites/v1.sh all

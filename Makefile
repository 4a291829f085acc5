# The two commands of the README: `make tables` (the main job) and `make test`.
# Both set up what is missing first (system libs when root, .venv, pinned packages).
SHELL := /bin/bash
VENV := .venv
export MUJOCO_GL ?= egl
PROFILE ?= quick
JOBS ?= 2

.PHONY: setup tables figures test smoke bench clean-results

setup:
	@bash scripts/setup.sh

tables: setup
	$(VENV)/bin/snakemake -j$(JOBS) tables --config profile=$(PROFILE)

figures: setup
	$(VENV)/bin/snakemake -j$(JOBS) figures --config profile=$(PROFILE)

test: setup
	$(VENV)/bin/python -m pytest -q tests

bench: setup
	$(VENV)/bin/sd bench env
	$(VENV)/bin/sd bench agent

# The two commands of the README: `make tables` (the main job) and `make test`.
# Both set up what is missing first (system libs when root, .venv, pinned packages).
# `make report` builds whatever the HTML report shows that is not there yet (figures after
# `make tables`) and then the report, <results root of PROFILE>/report.html.
SHELL := /bin/bash
VENV := .venv
export MUJOCO_GL ?= egl
PROFILE ?= quick
JOBS ?= 2
TEST_WORKERS ?= 2
SNAKEMAKE = $(VENV)/bin/snakemake

.PHONY: setup tables figures report test bench

setup:
	@bash scripts/setup.sh

tables: setup
	$(SNAKEMAKE) -j$(JOBS) tables --config profile=$(PROFILE)

figures: setup
	$(SNAKEMAKE) -j$(JOBS) figures --config profile=$(PROFILE)

# The profile's results root (its `results:` key), or its config error in one line.
define RESULTS_ROOT_PY
import sys
from analysis.study import load_study
from sd.errors import UserError
try:
    print(load_study({"profile": sys.argv[1]}).results)
except UserError as exc:
    sys.exit(f"study config error: {exc}")
endef
export RESULTS_ROOT_PY

# Snakemake's own --report-after-run: run `all` (tables and figures; finished runs are
# reused), then render every output marked for the report.
report: setup
	@root=$$($(VENV)/bin/python -c "$$RESULTS_ROOT_PY" $(PROFILE)) && set -x && \
	$(SNAKEMAKE) -j$(JOBS) all --config profile=$(PROFILE) \
		--report $$root/report.html --report-after-run

# Two pytest-xdist workers (TEST_WORKERS=0: one process); worksteal balances the long tests.
test: setup
	$(VENV)/bin/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal --durations=20 tests

bench: setup
	$(VENV)/bin/sd bench env
	$(VENV)/bin/sd bench agent

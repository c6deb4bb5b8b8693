# maskmvs_ros: `make demo` runs the main job, `make test` runs the tests.
# Each target creates or reuses .venv and installs the pinned requirements
# (requirements.txt) idempotently: a stamp file records what was installed.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stamp-install
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 73
PYTEST_ARGS ?=

.PHONY: setup demo test soak bench clean-venv

setup: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/maskmvs demo $(DEMO_ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -m "not soak" $(PYTEST_ARGS)

soak: $(STAMP)
	$(BIN)/python -m pytest -m soak -s $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/maskmvs bench $(BENCH_ARGS)

clean-venv:
	rm -rf $(VENV)

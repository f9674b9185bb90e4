# pneutdc: two commands do everything on a fresh machine.
#   make demo   the main job (creates .venv on first use)
#   make test   the whole test suite, linters and type checker included (creates .venv on first use)
#   make mutation  mutation testing of the core modules against the fast tests (long; times in docs/testing.md)

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PKGS   := src/pneutdc_common src/pneutdc_plant src/pneutdc_controller src/pneutdc_actuator src/pneutdc_analysis src/pneutdc_bringup
STAMP  := $(VENV)/.installed
# Every test run gets its own DDS domain so parallel runs never cross-talk.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MPLBACKEND ?= Agg

.PHONY: venv test lint demo reproduce benchmarks mutation colcon clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PKGS),$(p)/setup.py $(p)/package.xml)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e $(p))
	@touch $@

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# The tests run in two parts: those that hold no bound on the wall clock on TEST_WORKERS
# processes side by side (pytest-xdist), then those marked `alone` (realtime loops, reaction
# times: tests/conftest.py) one after the other with the machine to themselves.
TEST_WORKERS ?= 2
test: lint
	$(BIN)/python -m pytest -m "not alone" -n $(TEST_WORKERS) --dist loadfile
	$(BIN)/python -m pytest -m alone -p no:xdist

demo: $(STAMP)
	$(BIN)/pneutdc-demo

reproduce: $(STAMP)
	$(BIN)/pneutdc-sim reproduce --out runs/reproduce

mutation: $(STAMP)
	$(BIN)/python tools/mutation.py

benchmarks: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build install log .pytest_cache .ruff_cache

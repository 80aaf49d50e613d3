# Two entry points do all set-up on a fresh machine:
#   make run    - the main job: the whole stack (embedded zenoh router, policy cache, tracker,
#                 gateway + dashboard on http://127.0.0.1:8000/) with a simulated demo fleet;
#                 Ctrl-C stops everything
#   make test   - lint, types and the full test suite (what CI runs), then test-containers
# Also: make paper (replay the paper's scenario: table + plot), make bench (offline build),
# make bench-services (tracker load, kill -9 fail-over and gateway load through a real router),
# make test-containers (tests/containers against the project's image: docker, else podman;
# skipped with the reason where neither runs).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out

.PHONY: install run paper test test-containers lint types pytest bench bench-services soak clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

run: install
	$(BIN)/aislesight up

paper: install
	mkdir -p $(OUT)
	$(BIN)/aislesight replay --layout examples/paper/layout.json \
		--trajectory examples/paper/trajectory.csv --format table --plot $(OUT)/paper-scenario.png
	@echo "plot written to $(OUT)/paper-scenario.png"

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

types: install
	$(BIN)/mypy

pytest: install
	$(BIN)/pytest

test: lint types pytest test-containers

test-containers: install
	AISLESIGHT_TEST_TARGET=containers $(BIN)/pytest tests/containers

bench: install
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	$(BIN)/python bench/policy_build.py --connectivity 8 --report docs/performance/floors-offline.md
	$(BIN)/python bench/build_parts.py
	$(BIN)/python bench/core_step.py

SOAK_MINUTES ?= 10
SOAK_WORKERS ?= 500
SOAK_RATE_HZ ?= 10
soak: install
	$(BIN)/python bench/soak.py --minutes $(SOAK_MINUTES) --workers $(SOAK_WORKERS) --rate-hz $(SOAK_RATE_HZ)

TRACKER_FLOORS := docs/performance/floors-tracker.md
bench-services: install
	$(BIN)/python bench/tracker_load.py --workers 1000 --rate-hz 2 --burst-workers 400 \
		--report $(TRACKER_FLOORS)
	$(BIN)/python bench/tracker_load.py --layout warehouse-10-20-10-2-1 --goals 10 --model paper \
		--report $(TRACKER_FLOORS)
	$(BIN)/python bench/tracker_load.py --layout warehouse-10-20-10-2-1 --goals 10 --model planning \
		--report $(TRACKER_FLOORS)
	$(BIN)/python bench/tracker_failover.py
	$(BIN)/python bench/gateway_load.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis

# Every target creates .venv and installs the project when missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve demo test test-fast test-slow lint bench mutate clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

# API + workers + dashboard at http://127.0.0.1:8000 (OpenAPI at /docs); LBW_* variables configure it.
serve: $(STAMP)
	$(BIN)/lbw serve

demo: $(STAMP)
	$(BIN)/lbw figure town --town Town01 --out runs/town01.png
	$(BIN)/lbw sim-bench --town Town01 --traffic regular --seconds 60
	$(BIN)/lbw expert --suite nc-regular --town Town02 --episodes 5

# the default suite on TEST_WORKERS processes (pytest-xdist; 0 runs it in this one), then the
# dashboard in headless Chromium, one test at a time (without chromium they fail naming the
# install; LBW_SKIP_BROWSER_TESTS=1 skips them on purpose)
TEST_WORKERS ?= 2
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)
	$(BIN)/python -m pytest -q -m browser -rs

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check lbw backend tests benchmarks scripts
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/pip install -q -c constraints.txt -e '.[dev,bench]'
	$(BIN)/python benchmarks/sim_speed.py --json

# mutation testing of the modules in pyproject's [tool.mutmut] (docs/testing.md); not run by CI
mutate: $(STAMP)
	$(BIN)/pip install -q -c constraints.txt -e '.[dev,mutate]'
	$(BIN)/mutmut run --max-children 2
	$(BIN)/mutmut results
	$(BIN)/python scripts/mutation_report.py

clean:
	rm -rf $(VENV)

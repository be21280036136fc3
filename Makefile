# Two commands do everything on a fresh machine:
#   make demo   sets up .venv and records, inspects and reports greedy pursuit on grid3x3 P6-E3
#   make test   sets up .venv and runs the default test suite
# torch is installed first, pinned, so pip takes the local CPU wheel instead of a CUDA build.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO := runs/demo-$(shell date +%Y%m%d-%H%M%S)

.PHONY: venv demo test test-all lint clean-venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 2; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/rerun analytics disable >/dev/null 2>&1 || true
	touch $(STAMP)

demo: venv
	$(BIN)/pepcrl-tools maps list
	$(BIN)/pepcrl-tools record --map grid3x3 --scenario P6-E3 --algo greedy --episodes 20 --seed 1 --workers 2 --out $(DEMO)
	$(BIN)/pepcrl-tools inspect $(DEMO)
	$(BIN)/pepcrl-tools report $(DEMO) --plots $(DEMO)/plots
	@echo "demo run: $(DEMO)"

test: venv
	$(BIN)/python -m pytest -q

test-all: venv
	$(BIN)/python -m pytest -q -m ""

lint: venv
	$(BIN)/ruff check .
	$(BIN)/mypy pepcrl_tools recorders analysis maps
	$(BIN)/lint-imports

clean-venv:
	rm -rf $(VENV)

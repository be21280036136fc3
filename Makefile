# Two commands do everything on a fresh machine:
#   make demo   sets up .venv, trains pepcrl briefly on grid3x3 P6-E3, evaluates it beside
#               greedy and random, reports them (--paper, plots) and saves one episode as .rrd
#               (the evaluation it views is recorded at --detail full, for the traffic dots)
#   make test   sets up .venv and runs the default test suite
# torch is installed first, pinned, so pip takes the local CPU wheel instead of a CUDA build.

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO := runs/demo-$(shell date +%Y%m%d-%H%M%S)
# The demo's size: training epochs, its training flags, evaluation episodes per policy.
DEMO_EPOCHS ?= 20
DEMO_TRAIN ?= --max-cap 120
DEMO_EVAL ?= 10
DEMO_WORLD := --map grid3x3 --scenario P6-E3 --workers 2

.PHONY: venv demo test test-all lint clean-venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (set PYTHON=...)"; exit 2; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/rerun analytics disable >/dev/null 2>&1 || true
	@$(BIN)/python -c 'from pepcrl_tools.sim import fastpath; print("the world'"'"'s libsumo reads:", fastpath.status())'
	@$(BIN)/python -c 'from recorders import stepcodec; print("the log'"'"'s step encoder:", stepcodec.status())'
	touch $(STAMP)

demo: venv
	@start=$$(date +%s); set -e; \
	echo "== 1/5 train pepcrl for $(DEMO_EPOCHS) epochs"; \
	$(BIN)/pepcrl-tools record $(DEMO_WORLD) --algo pepcrl --epochs $(DEMO_EPOCHS) $(DEMO_TRAIN) --seed 1 --out $(DEMO)/pepcrl; \
	echo "== 2/5 evaluate its last checkpoint, greedy and random on the same $(DEMO_EVAL) episode seeds"; \
	$(BIN)/pepcrl-tools record $(DEMO_WORLD) --checkpoint $(DEMO)/pepcrl --episodes $(DEMO_EVAL) --seed 7 --detail full --out $(DEMO)/pepcrl-eval; \
	$(BIN)/pepcrl-tools record $(DEMO_WORLD) --algo greedy --episodes $(DEMO_EVAL) --seed 7 --out $(DEMO)/greedy; \
	$(BIN)/pepcrl-tools record $(DEMO_WORLD) --algo random --episodes $(DEMO_EVAL) --seed 7 --out $(DEMO)/random; \
	echo "== 3/5 report: Table III beside the paper's figures; plots (training curves, PN loss, case study, congestion)"; \
	$(BIN)/pepcrl-tools report $(DEMO)/pepcrl-eval $(DEMO)/greedy $(DEMO)/random $(DEMO)/pepcrl --paper --plots $(DEMO)/plots; \
	$(BIN)/pepcrl-tools report $(DEMO)/pepcrl-eval $(DEMO)/greedy $(DEMO)/random --paired random; \
	echo "== 4/5 the training run's greedy test episodes, one per epoch"; \
	$(BIN)/pepcrl-tools report $(DEMO)/pepcrl --kind test; \
	echo "== 5/5 one evaluation episode of the trained policy as a Rerun recording"; \
	$(BIN)/pepcrl-tools view $(DEMO)/pepcrl-eval --episode 0 --save $(DEMO)/pepcrl-eval-ep0.rrd; \
	echo ""; \
	echo "demo run: $(DEMO) (plots in $(DEMO)/plots), $$(( $$(date +%s) - start )) s"; \
	echo "open the episode:      $(BIN)/rerun $(DEMO)/pepcrl-eval-ep0.rrd"; \
	echo "or, with no display:   $(BIN)/pepcrl-tools view $(DEMO)/pepcrl-eval --serve"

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

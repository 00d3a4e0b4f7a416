# Two commands do everything on a fresh machine:  make demo  |  make test
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export SDL_VIDEODRIVER ?= dummy

.PHONY: demo test test-all setup bench clean

setup: $(STAMP)

# CPU torch first and pinned: an unpinned torch requirement would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# The headline in miniature: the shipped learned tendency and the MPC baseline on the same 3 episodes of the
# paper's traffic, then the paired comparison (about 2 minutes here).
demo: $(STAMP)
	@d=runs/demo-$$(date +%Y%m%d-%H%M%S); \
	$(BIN)/tendency evaluate --agent tendency --scenario dense-highway --variant paper --episodes 3 --seed 0 --out $$d/learned && \
	$(BIN)/tendency evaluate --agent mpc --scenario dense-highway --variant paper --episodes 3 --seed 0 --out $$d/mpc && \
	$(BIN)/tendency compare $$d/learned --baseline $$d/mpc && echo "run directories: $$d"

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m "slow or not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/planner_latency.py

clean:
	rm -rf $(VENV) runs .pytest_cache

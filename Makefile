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
	# CommonRoad's curvilinear frame (curved roads): without its dependencies, whose commonroad-io pins the
	# protobuf 3.20 that TensorBoard and Ray refuse; its compiled coordinate system needs numpy only
	$(BIN)/python -m pip install --quiet --no-deps "commonroad-clcs==2025.2.0"
	touch $(STAMP)

# The paper's Section VI in miniature: every agent (shipped learned tendency, MPC, SAC end-to-end, greedy rule,
# tendency 0) on the same episodes, the other scenarios and a density sweep, then the table, figures, videos
# and a self-contained HTML report (`tendency reproduce --preset quick`, a few minutes on 2 cores).
demo: $(STAMP)
	@d=runs/demo-$$(date +%Y%m%d-%H%M%S); \
	$(BIN)/tendency reproduce --preset quick --jobs 2 --out $$d && echo "open $$d/report.html"

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m "slow or not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/planner_latency.py

clean:
	rm -rf $(VENV) runs .pytest_cache

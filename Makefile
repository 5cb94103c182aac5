# Two commands set up a fresh machine:
#   make demo   install and run the main job
#   make test   install and run the test suite
# and one runs the quick part of the suite while you work:
#   make test-fast   the tests not marked slow
# and one checks the package as users install it:
#   make wheel-check   build the wheel, install it in a fresh venv, drive from outside the checkout
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# torch first, pinned: this release's CPU wheel installs in seconds, and the
# project's own range (pyproject.toml) is then already satisfied.
TORCH  ?= torch==2.13.0

# The tests run on one worker process per CPU (pytest-xdist), each compiling or loading the numba
# kernels once; at most 8 workers, as one can hold up to 2 GB. --dist loadgroup keeps the tests
# marked xdist_group("NAME") on one worker. The report ends with the 15 slowest tests.
TEST_WORKERS ?= logical
PYTEST := $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --maxprocesses 8 --dist loadgroup --durations 15

.PHONY: demo test test-fast results wheel-check bench clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed: $(BIN)/activate pyproject.toml
	$(BIN)/pip install -q "$(TORCH)"
	$(BIN)/pip install -q -e ".[osm,dev,ray,rl]"
	touch $@

demo: $(VENV)/.installed
	$(BIN)/leader viz

test: $(VENV)/.installed
	$(PYTEST)

test-fast: $(VENV)/.installed
	$(PYTEST) -m "not slow"

# docs/results.md from the kept run logs, results/<set>/ (results/README.md)
results: $(VENV)/.installed
	$(BIN)/leader eval --results-page

# The maps, the scenes and the shipped checkpoint must come from the installed
# package, so the commands run in an empty folder with a venv that never saw the
# checkout. build/ goes first: setuptools reuses it, and a file deleted here
# would still ship.
wheel-check:
	rm -rf build
	set -e; tmp=$$(mktemp -d); trap 'rm -rf "$$tmp"' EXIT; \
	$(PYTHON) -m pip wheel -q --no-deps -w "$$tmp/dist" .; \
	$(PYTHON) -m venv "$$tmp/venv"; \
	"$$tmp/venv/bin/pip" install -q "$(TORCH)"; \
	"$$tmp/venv/bin/pip" install -q "$$(ls "$$tmp"/dist/leader_py-*.whl)[osm]"; \
	cd "$$tmp"; \
	venv/bin/leader maps info magic --json; \
	venv/bin/leader drive --map magic --steps 3 --trials 5 --planner leader --no-progress

bench: $(VENV)/.installed
	$(BIN)/python bench/maps.py

clean:
	rm -rf $(VENV)

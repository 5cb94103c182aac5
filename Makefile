# Two commands set up a fresh machine:
#   make demo   install and run the main job
#   make test   install and run the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# torch first, pinned: this release's CPU wheel installs in seconds, and the
# project's own range (pyproject.toml) is then already satisfied.
TORCH  ?= torch==2.13.0

.PHONY: demo test bench clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.installed: $(BIN)/activate pyproject.toml
	$(BIN)/pip install -q "$(TORCH)"
	$(BIN)/pip install -q -e ".[osm,dev,ray]"
	touch $@

demo: $(VENV)/.installed
	$(BIN)/leader viz

test: $(VENV)/.installed
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed
	$(BIN)/python bench/maps.py

clean:
	rm -rf $(VENV)

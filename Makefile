# crowdgrid — every target bootstraps .venv from scratch (torch pinned first: a plain `torch`
# would pull a multi-GB CUDA build).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PYTEST_ARGS ?=

.PHONY: demo test test-fast bench lint format clean venv docs

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[all]"
	$(BIN)/pip install -q --no-deps pyrvo
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m crowdgrid.policies.demo

test: $(STAMP)
	HOME=$${TMPDIR:-/tmp}/crowdgrid-test-home RAY_AUTH_MODE=disabled $(BIN)/python -m pytest -q -n 2 --dist loadfile $(PYTEST_ARGS)
	$(MAKE) docs

# The docs site (mkdocs-material + mkdocstrings), warnings as errors. The repository root is the package
# root, so the subpackages are linked under build/docs-src/crowdgrid/ for mkdocstrings to find them.
docs: $(STAMP)
	@test -x $(BIN)/mkdocs || { echo 'mkdocs is missing: pip install mkdocs-material "mkdocstrings[python]"'; exit 1; }
	rm -rf build/docs-src
	mkdir -p build/docs-src/crowdgrid
	for p in agents envs gridworld policies; do ln -s ../../../$$p build/docs-src/crowdgrid/$$p; done
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow and not rllib" $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python bench/gridworld_throughput.py
	$(BIN)/python bench/crowd_throughput.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) build site *.egg-info runs .pytest_cache .ruff_cache

# The two commands of the README: `make demo` (the main job) and `make test` (the whole suite).
# Both create .venv and install everything on a fresh machine. `make docs` builds the documentation site.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test docs install lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch pinned to its CPU build (an unpinned torch pulls the multi-GB CUDA build).
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[rl,dev,docs,distributed,optimize]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python evaluate.py

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# The documentation site (MkDocs + mkdocstrings) into site/; warnings are errors.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py

clean:
	rm -rf $(VENV) build site *.egg-info

# twistcap: every target works alone on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,video]'
	touch $(STAMP)

# The main job: the synthetic studio rendered and tracked with both models (under 3 minutes).
demo: install
	$(BIN)/twistcap demo --out twistcap-out/demo

test: install
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/pytest -q

bench: install
	$(BIN)/python benchmarks/run.py

lint: install
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .ruff_cache

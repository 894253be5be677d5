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
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Until the tracker lands: the paper's convergence experiment and pictures of the default human.
demo: install
	$(BIN)/twistcap experiment convergence --out twistcap-out/convergence
	$(BIN)/twistcap model show --out twistcap-out/model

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

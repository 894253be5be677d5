# twistcap: every target works alone on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# test workers: one per core, at most 4 (each holds the recording's models and run folders)
TEST_WORKERS := $(shell n=$$(nproc 2>/dev/null || echo 1); [ "$$n" -gt 4 ] && n=4; echo $$n)

.PHONY: install demo test bench results lint clean

install: $(STAMP)

$(STAMP): pyproject.toml tools/js/package-lock.json
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,video,batch,opensim]'
	@# the Khronos glTF validator for the tests (npm registry); without npm those tests skip
	if command -v npm >/dev/null; then cd tools/js && npm ci --no-audit --no-fund --silent; \
	else echo "npm not found: the glTF validator tests will be skipped"; fi
	touch $(STAMP)

# The main job: the synthetic studio rendered, prepared and tracked with both models.
demo: install
	$(BIN)/twistcap demo --out twistcap-out/demo

test: install
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/lint-imports
	@# each worker takes whole files, so that their module fixtures are built once
	$(BIN)/pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: install
	$(BIN)/python benchmarks/run.py

# Every figure of docs/results.md and the README's table, measured again, then the pages written.
results: install
	$(BIN)/twistcap demo --out twistcap-out/demo --quiet
	rm -rf twistcap-out/pose2sim  # from an empty folder: the segmentation is measured, not its cache
	$(BIN)/twistcap track examples/pose2sim-demo/track.toml --out twistcap-out/pose2sim --quiet
	$(BIN)/python tools/screenshot_report.py twistcap-out/pose2sim twistcap-out/pose2sim/report_frame50.png 50
	$(BIN)/twistcap calibration intrinsics tests/data/pose2sim-calibration/intrinsics/int_cam01_img/*.jpg \
		--board checkerboard:4x7:60mm --camera cam01 --out twistcap-out/calibration/cam01.toml \
		--figures twistcap-out/calibration/figures
	$(BIN)/python tools/angles_table.py --frames 60 --out twistcap-out/angles
	$(BIN)/python tools/calibration_table.py --person-frames 100
	$(BIN)/twistcap experiment convergence --out twistcap-out/convergence
	$(BIN)/twistcap experiment grid --out twistcap-out/grid
	$(BIN)/python benchmarks/run.py
	$(BIN)/python tools/results_page.py

lint: install
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .ruff_cache

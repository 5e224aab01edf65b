# One command each: `make demo`, `make test`, `make lab`. Everything runs in .venv, created when missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Pins torch to the CPU build (2.13.0) so pip never pulls a multi-GB CUDA wheel; `make ... PIP_CONSTRAINT=` lifts it.
PIP_CONSTRAINT ?= $(CURDIR)/.ci/constraints.txt
export PIP_CONSTRAINT
STAMP := $(VENV)/.installed
SAMPLES_STAMP := data_samples/generated/.complete
PYTEST_OPTS ?=

.PHONY: all demo test lint unit notebooks lab samples checkpoints real-checkpoints bench clean strip

all: test

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml .ci/constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

# Renders the sample videos from their seeds; a no-op when they exist for the current mode.
samples: $(STAMP)
	$(BIN)/python -m helpers samples

demo: $(STAMP)
	$(BIN)/python -m helpers samples
	$(BIN)/python -m helpers demo

lint: $(STAMP)
	$(BIN)/ruff check helpers tests bench

test: $(STAMP) lint
	WORKBOOK_QUICK=1 $(BIN)/python -m helpers samples
	WORKBOOK_QUICK=1 $(BIN)/python -m pytest --nbmake --nbmake-timeout=900 tests notebooks --durations=10 $(PYTEST_OPTS)

unit: $(STAMP)
	WORKBOOK_QUICK=1 $(BIN)/python -m pytest tests --durations=10 $(PYTEST_OPTS)

notebooks: $(STAMP)
	WORKBOOK_QUICK=1 $(BIN)/python -m helpers samples
	WORKBOOK_QUICK=1 $(BIN)/python -m pytest --nbmake --nbmake-timeout=900 notebooks --durations=10

# The click tool (notebook 03) needs ipympl's JupyterLab extension: installed with the package, checked here.
lab: $(STAMP)
	@$(BIN)/jupyter labextension list 2>&1 | grep -q "jupyter-matplotlib.*enabled.*OK" \
	  || { echo "ipympl's JupyterLab extension is missing: $(BIN)/pip install --force-reinstall ipympl"; exit 1; }
	@echo "JupyterLab starts below: open the http://127.0.0.1:8888/lab?token=... URL it prints (Ctrl-C stops it)"
	$(BIN)/jupyter lab notebooks --no-browser --ip=127.0.0.1 --port=8888 $(if $(filter 0,$(shell id -u)),--allow-root)

# The paper's pair (CenterNet + 2-stack hourglass from scratch), then beyond the paper the pretrained pair
# (EfficientNet-Lite0 from ImageNet, look-alike composites and renders) chosen on held-out photos (docs/results.md):
# about 17 + 44 min.
checkpoints: $(STAMP)
	$(BIN)/python -m helpers samples
	$(BIN)/python -m helpers train --preset samples --out data_samples/checkpoints --overwrite
	$(BIN)/python -m helpers train --preset samples --detector-net efficientnet_detector --keypoint-net efficientnet \
		--out data_samples/checkpoints/pretrained --overwrite

# The shipped LM-O networks (needs ../shared/data/lmo_scene2_dev; about 45 min on 2 cores): the recipe chosen on the
# tuning arrangement and by leaving one arrangement out (docs/results.md), trained on the training arrangements
# (lmo_obj8_heldout, scored on the held-out one), then on every arrangement (lmo_obj8). `python -m helpers real`
# alone runs the study of mixes.
real-checkpoints: $(STAMP)
	$(BIN)/python -m helpers real --out results/real_frames --mixes composites --final composites --ship --overwrite \
		--detector-net efficientnet_detector --detector-mix renders --keypoint-net efficientnet \
		--surface-keypoints 32 --steps 1000

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

strip: $(STAMP)
	$(BIN)/nbstripout notebooks/*.ipynb

clean:
	rm -rf results .pytest_cache

# Two entry points (see README): `make run` and `make test`. Both set up .venv first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt torch==2.13.0
	$(BIN)/pip install -q -c constraints.txt -e ".[train,dev]"
	touch $(STAMP)

setup: $(STAMP)

# The main job: train the frozen intent estimator named in the default config (once), then the league.
run: $(STAMP)
	test -f runs/estimator/estimator.json || $(BIN)/python -m learners.estimator --config configs/default.yaml --out runs/estimator
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m league.run --config configs/default.yaml

test: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest tests

lint: $(STAMP)
	$(BIN)/ruff check .

.PHONY: setup run test lint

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

# The frozen intent estimator configs/default.yaml names in env.estimator (tests/configs checks they agree).
ESTIMATOR := runs/estimator-all

# The main job: train that estimator (once), then the league.
run: $(STAMP)
	test -f $(ESTIMATOR)/estimator.json || $(BIN)/python -m learners.estimator --config configs/default.yaml --out $(ESTIMATOR)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m league.run --config configs/default.yaml

test: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest tests

lint: $(STAMP)
	$(BIN)/ruff check .

.PHONY: setup run test lint

# Two commands for a fresh clone (only Python >= 3.11 needed):
#   make demo   sets up .venv and runs the main job: a simulated tour, plotted to runs/basic.png
#   make test   sets up .venv (with the test and bench extras), checks lint and formatting (ruff),
#               and runs the whole suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test bench clean

$(BIN)/gimbal: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	@touch $@

demo: $(BIN)/gimbal
	$(BIN)/gimbal run config/tours/basic.toml --plot runs/basic.png

test: $(BIN)/gimbal
	$(BIN)/ruff check controller sim tests models
	$(BIN)/ruff format --check controller sim tests models
	$(BIN)/python -m pytest

bench: $(BIN)/gimbal
	$(BIN)/gimbal bench quaternion
	$(BIN)/gimbal bench planner
	$(BIN)/gimbal bench sim
	$(BIN)/gimbal bench video

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis .ruff_cache

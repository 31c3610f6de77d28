# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create/refresh .venv/ and install the project into it (editable); a second run
# reinstalls nothing unless setup.py changed.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_ARGS ?=

.PHONY: venv demo test lint clean

venv: $(STAMP)

$(STAMP): setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet -e ".[ros,onnx,dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/semarflow demo $(DEMO_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) build install log out .pytest_cache .ruff_cache

# treadmap — all set-up happens here; nothing needs installing by hand.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed-stamp
UV_VER  := 0.13.15
PYTEST_ARGS ?=

.PHONY: venv demo test bench eval lint lock clean

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check uv==$(UV_VER)
	$(BIN)/uv pip install -q -p $(BIN)/python -r requirements.lock
	$(BIN)/uv pip install -q -p $(BIN)/python --no-deps -e .
	touch $(STAMP)

venv: $(STAMP)

demo: venv
	$(BIN)/treadmap demo

test: venv
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: venv
	$(BIN)/python bench/run.py

eval: venv
	$(BIN)/python tools/evalchain.py

lint: venv
	$(BIN)/ruff check plugin tests bench tools
	$(BIN)/mypy

lock:
	$(BIN)/uv pip compile pyproject.toml --extra dev -o requirements.lock -p $(BIN)/python

clean:
	rm -rf $(VENV) .treadmap .pytest_cache

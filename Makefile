# Two commands do all the set-up on a fresh clone:
#   make demo   -> venv + package + the demo on the embedded default data
#   make test   -> venv + package + test tools + the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test

.PHONY: demo test lint bench clean system-deps

# open3d needs Debian's libusb-1.0-0 at import time; install it when missing (root) or say how.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q libusb-1.0-0 >/dev/null; \
	  else \
	    echo "open3d needs libusb-1.0: run 'sudo apt-get install libusb-1.0-0' and retry" >&2; exit 1; \
	  fi; \
	fi

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	@touch $@

$(TSTAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[test]'
	@touch $@

demo: system-deps $(STAMP)
	$(BIN)/blendwalk demo

# pytest exits 5 when it collects nothing: that is a failure, not a pass.
test: system-deps $(TSTAMP)
	@$(BIN)/python -m pytest -q; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi; exit $$rc

lint: $(TSTAMP)
	$(BIN)/ruff check planner retarget drivers sim blendwalk tests bench
	$(BIN)/mypy planner retarget drivers sim blendwalk

bench: $(STAMP)
	$(BIN)/python bench/collision.py --json out/bench/collision.json

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache

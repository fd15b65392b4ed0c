# Two commands do all the set-up on a fresh clone:
#   make demo   -> venv + package + the demo on the embedded default data
#   make test   -> venv + package + test tools + the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test

.PHONY: demo test lint bench clean system-deps

# Debian packages the Python wheels load at run time: open3d needs libusb-1.0-0, MuJoCo's headless renderer (the
# physics twin's videos) libosmesa6. Installed when missing (as root), or the command to run is printed.
SYSTEM_LIBS := libusb-1.0.so.0:libusb-1.0-0 libOSMesa.so:libosmesa6
system-deps:
	@missing=""; for pair in $(SYSTEM_LIBS); do lib=$${pair%%:*}; pkg=$${pair##*:}; \
	  ldconfig -p 2>/dev/null | grep -q "$$lib" || missing="$$missing $$pkg"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "installing$$missing (needed by open3d and MuJoCo's renderer)"; \
	    apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$missing >/dev/null; \
	  else \
	    echo "blendwalk needs$$missing: run 'sudo apt-get install$$missing' and retry" >&2; exit 1; \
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

# pytest exits 5 when it collects nothing: that is a failure, not a pass. Two worker processes (pytest-xdist):
# one per core of the 2-core development machine.
test: system-deps $(TSTAMP)
	@$(BIN)/python -m pytest -q -n 2; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi; exit $$rc

lint: $(TSTAMP)
	$(BIN)/ruff check planner retarget drivers sim blendwalk tests bench
	$(BIN)/mypy planner retarget drivers sim blendwalk

bench: $(STAMP)
	$(BIN)/python bench/collision.py --json out/bench/collision.json

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache

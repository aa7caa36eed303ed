# Quick start: `make demo` (set up, then run the demo) and `make test` (set up, then run the tests).
# The venv gets the small CPU build of PyTorch (constraints-cpu.txt); see the README for CUDA.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
EXTRAS ?= dev,data,export
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

$(STAMP): pyproject.toml constraints-cpu.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints-cpu.txt -e '.[$(EXTRAS)]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/bdtrack demo --out demo_out

# The tests of the exported runtimes run in a pytest process of their own: with OpenVINO and ONNX Runtime
# loaded into the same process as the training tests, the suite ended in a segfault inside native code.
# So the other process makes backend auto pick PyTorch (BDTRACK_BACKEND=torch; src/bdtrack/tracking/backend.py).
EXPORT_TESTS := tests/export

test: $(STAMP)
	HF_HUB_OFFLINE=1 $(PY) -m pytest $(EXPORT_TESTS)
	HF_HUB_OFFLINE=1 BDTRACK_BACKEND=torch $(PY) -m pytest tests $(addprefix --ignore=,$(EXPORT_TESTS))

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

bench: $(STAMP)
	$(VENV)/bin/bdtrack profile

clean:
	rm -rf $(VENV) demo_out .pytest_cache

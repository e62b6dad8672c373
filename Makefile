# The two commands of the README: `make demo` and `make test`. Everything else
# is reachable from them; each target sets up what it needs on a fresh machine.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
OUT ?= out
export PYTHONHASHSEED := 0

.PHONY: all setup build test test-rust test-python demo bench lint fmt clean

all: test

$(PY):
	python3 -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# Editable install: maturin builds extender._core (release) into python/extender/.
setup: $(PY)
	$(PIP) install --quiet maturin
	$(PIP) install --quiet -e '.[test,dev]'

build: setup
	cargo build --release --bin extender-rt

test-rust:
	cargo test --workspace

test-python: setup
	$(PY) -m pytest -q

test: setup test-rust test-python

# Design, identification, the spring and wire experiments at 1 kHz through the Rust
# runtime, a real-time extender-rt run, figures, out/claims.md and out/summary.json.
demo: build
	$(PY) -m extender.cli reproduce --out $(OUT)

bench: setup
	$(PIP) install --quiet -e '.[test,dev,bench]'
	cargo bench --workspace
	for f in benches/bench_*.py; do $(PY) $$f || exit 1; done

lint: setup
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings
	$(VENV)/bin/ruff check python tests benches
	$(VENV)/bin/ruff format --check python tests benches
	$(PY) -m mypy.stubtest extender._core
	$(VENV)/bin/mypy

fmt: setup
	cargo fmt --all
	$(VENV)/bin/ruff format python tests benches
	$(VENV)/bin/ruff check --fix python tests benches

clean:
	cargo clean
	rm -rf $(VENV) $(OUT) python/extender/_core*.so

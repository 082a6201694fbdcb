# rad_envs developer commands. `make help` lists them; `make test` is what CI runs.
SHELL := /bin/bash
.DEFAULT_GOAL := help

# The virtualenv lives outside the clone, keyed by a hash of the pins, so that repeated runs on a
# machine reuse it while a change of pins (or a fresh machine) builds a new one.
PINS := requirements/dev.txt
VENV ?= $(HOME)/.cache/rad_envs/venv-$(shell sha256sum $(PINS) | cut -c1-12)
PY := $(VENV)/bin/python
export PATH := $(VENV)/bin:$(PATH)
export VIRTUAL_ENV := $(VENV)
export HYPOTHESIS_PROFILE ?= ci

.PHONY: help
help: ## List the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-14s %s\n", $$1, $$2}'

# No prerequisite: the path already holds the hash of the pins, and a fresh clone's newer file
# times must not trigger a reinstall.
$(VENV)/.complete:
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -r $(PINS)
	touch $@

.PHONY: venv
venv: $(VENV)/.complete ## Create the cached virtualenv with every pinned dependency

.PHONY: build
build: venv ## Build the Rust extension (release) and install rad_envs editable into the venv
	maturin develop --release -q

.PHONY: build-inplace
build-inplace: venv ## Build the extension into rad_envs/ without installing (for worktrees)
	PYO3_PYTHON=$(PY) PYO3_BUILD_EXTENSION_MODULE=1 cargo build -q --release -p rad_py
	cp target/release/lib_core.so rad_envs/_core.abi3.so

.PHONY: format
format: venv ## Format Rust and Python code
	cargo fmt --all
	ruff format rad_envs tests benchmarks
	ruff check --fix rad_envs tests benchmarks

.PHONY: lint
lint: venv ## cargo fmt --check, clippy -D warnings, ruff
	cargo fmt --all -- --check
	PYO3_PYTHON=$(PY) cargo clippy -q --workspace --all-targets -- -D warnings
	ruff check rad_envs tests benchmarks
	ruff format --check rad_envs tests benchmarks

.PHONY: test-rust
test-rust: ## Rust unit, property and doc tests (no Python needed)
	cargo test -q --release

.PHONY: test-python
test-python: build ## pytest over tests/ and the package doctests
	$(PY) -m pytest -q tests --doctest-modules rad_envs --doctest-glob=README.md README.md

.PHONY: test
test: venv lint test-rust test-python ## Set up and run every check CI runs

.PHONY: demo
demo: build ## Set up and run the main job on its defaults
	$(VENV)/bin/rad-envs demo

.PHONY: bench
bench: build ## Benchmarks (Rust criterion + Python scripts); see benchmarks/README.md
	cargo bench -p rad_core
	$(PY) benchmarks/bench_dfa.py
	$(PY) benchmarks/bench_letter.py
	$(PY) benchmarks/bench_buttons_rooms.py
	$(PY) benchmarks/bench_rerun.py --parallel

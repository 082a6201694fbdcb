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
	cd $(FUZZ_DIR) && cargo fmt
	ruff format rad_envs tests benchmarks docs
	ruff check --fix rad_envs tests benchmarks docs

.PHONY: lint
lint: build ## cargo fmt --check (the fuzz crate too), clippy -D warnings, ruff, the _core stubs against the extension
	cargo fmt --all -- --check
	cd $(FUZZ_DIR) && cargo fmt --check
	PYO3_PYTHON=$(PY) cargo clippy -q --workspace --all-targets -- -D warnings
	ruff check rad_envs tests benchmarks docs
	ruff format --check rad_envs tests benchmarks docs
	$(PY) -m mypy.stubtest --mypy-config-file pyproject.toml rad_envs._core

.PHONY: test-rust
test-rust: ## Rust unit, property and doc tests (no Python needed)
	cargo test -q --release

.PHONY: test-python
test-python: build ## pytest over tests/ and the package doctests
	$(PY) -m pytest -q tests --doctest-modules rad_envs --doctest-glob=README.md README.md

# What a user without Rust installs: the abi3 wheel, built once. `test-wheel` installs it into a
# fresh virtualenv whose PATH holds no cargo or rustc, with binary packages only (the pins where
# they apply), and runs the smoke tests from an empty directory, so the installed copy is the
# one imported.
WHEEL_DIR := dist
SMOKE_VENV ?= $(CURDIR)/target/smoke-venv
SMOKE_PATH := $(SMOKE_VENV)/bin:/usr/local/bin:/usr/bin:/bin

.PHONY: wheel
wheel: venv ## Build the abi3 wheel into dist/ (maturin build --release)
	rm -rf $(WHEEL_DIR)
	maturin build --release --interpreter $(PY) --out $(WHEEL_DIR)

.PHONY: test-wheel
test-wheel: wheel ## Install the wheel into a fresh venv without cargo on PATH; run the smoke tests there
	rm -rf $(SMOKE_VENV)
	$(PY) -m venv $(SMOKE_VENV)
	env PATH=$(SMOKE_PATH) bash -c 'if command -v cargo || command -v rustc; then \
		echo "test-wheel: Rust is on the smoke PATH $(SMOKE_PATH)" >&2; exit 1; fi'
	env PATH=$(SMOKE_PATH) $(SMOKE_VENV)/bin/pip install -q --only-binary=:all: -c $(PINS) \
		"$$(ls $(WHEEL_DIR)/rad_envs-*-abi3-*.whl)[embedding,pettingzoo]" pytest
	tmp=$$(mktemp -d) && cp tests/test_smoke.py $$tmp/ && cd $$tmp && \
		$(SMOKE_VENV)/bin/python -c 'import rad_envs, sys; p = rad_envs.__file__; \
		print("test-wheel: rad_envs from", p); assert p.startswith(sys.prefix), p' && \
		env -u VIRTUAL_ENV PATH=$(SMOKE_PATH) timeout 900 $(SMOKE_VENV)/bin/python -m pytest -q \
		-p no:cacheprovider -W error -o "markers=smoke: the installed-wheel smoke tests" \
		-m smoke test_smoke.py; status=$$?; rm -rf $$tmp; exit $$status

# autodoc imports the package, so the docs need the built extension, as the Python tests do.
.PHONY: docs
docs: build ## Build the documentation into docs/_build/html (Sphinx; warnings are errors)
	$(PY) -m sphinx -b html -W --keep-going -q docs docs/_build/html

# cargo fuzz passes -Z flags to rustc: the nightly toolchain where one is installed, else the
# stable compiler with RUSTC_BOOTSTRAP (no sanitizer is needed for this safe-Rust core).
FUZZ_DIR := rust/rad_core/fuzz
FUZZ_TARGETS := dfa_ops from_dict layout env cdfa cdfa_arrays
FUZZ_RUNS ?= 10000000
FUZZ_SMOKE_S ?= 15
FUZZ_CARGO := $(shell cargo +nightly --version >/dev/null 2>&1 && echo "cargo +nightly" || echo "env RUSTC_BOOTSTRAP=1 cargo")
CARGO_FUZZ_VERSION := 0.13.2

.PHONY: fuzz-tools
fuzz-tools: ## Install cargo-fuzz if missing (kept in ~/.cargo/bin between runs)
	@cargo fuzz --version 2>/dev/null | grep -q $(CARGO_FUZZ_VERSION) || \
		cargo install -q cargo-fuzz --version $(CARGO_FUZZ_VERSION) --locked

# A run toward FUZZ_RUNS may span machines: `make fuzz-pack` stores each working corpus,
# minimised (libFuzzer's -merge=1), as corpora/<target>.tar.gz, a reproducible archive that is
# committed, and `make fuzz` starts from it when corpus/<target> is empty.
.PHONY: fuzz
fuzz: fuzz-tools ## Fuzz each target for FUZZ_RUNS executions, one after another (see benchmarks/README.md)
	cd $(FUZZ_DIR) && set -o pipefail && for t in $(FUZZ_TARGETS); do \
		mkdir -p corpus/$$t && \
		if [ -f corpora/$$t.tar.gz ] && [ -z "$$(ls -A corpus/$$t)" ]; then \
			tar -xzf corpora/$$t.tar.gz -C corpus/$$t; fi && \
		$(FUZZ_CARGO) fuzz run --sanitizer none $$t corpus/$$t seeds/$$t -- \
			-runs=$(FUZZ_RUNS) -print_final_stats=1 || exit 1; \
	done

.PHONY: fuzz-pack
fuzz-pack: fuzz-tools ## Minimise each target's working corpus into corpora/<target>.tar.gz (to commit)
	cd $(FUZZ_DIR) && set -o pipefail && mkdir -p corpora && for t in $(FUZZ_TARGETS); do \
		[ -n "$$(ls -A corpus/$$t 2>/dev/null)" ] || continue; \
		rm -rf target/min/$$t && mkdir -p target/min/$$t && \
		$(FUZZ_CARGO) fuzz run --sanitizer none $$t target/min/$$t corpus/$$t -- \
			-merge=1 2>&1 | tail -2 && \
		tar --sort=name --mtime=@0 --owner=0 --group=0 --numeric-owner -C target/min/$$t \
			-cf - . | gzip -n -9 > corpora/$$t.tar.gz || exit 1; \
	done

.PHONY: fuzz-smoke
fuzz-smoke: fuzz-tools ## A short run (FUZZ_SMOKE_S seconds) of every fuzz target from its seeds
	cd $(FUZZ_DIR) && set -o pipefail && for t in $(FUZZ_TARGETS); do \
		mkdir -p corpus/$$t && \
		$(FUZZ_CARGO) fuzz run --sanitizer none $$t corpus/$$t seeds/$$t -- \
			-max_total_time=$(FUZZ_SMOKE_S) -print_final_stats=1 2>&1 | tail -4 || exit 1; \
	done

.PHONY: test
test: venv lint test-rust test-python test-wheel docs fuzz-smoke ## Set up and run every check CI runs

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

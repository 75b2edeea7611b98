# nop: two entry points for a fresh machine, `make demo` and `make test`.
# Everything lives in .venv at the root; the Rust extension is built with maturin.

VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.deps-installed
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(abspath $(VENV))/bin:$(PATH)

.PHONY: setup build build-test demo lint docs docs-results test test-rust test-python bench clean

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "maturin>=1.8,<2"
	touch $@

setup: $(STAMP)

# Release build of the extension with its runtime dependencies.
build: $(STAMP)
	$(VENV)/bin/maturin develop --release -q

# The same plus the test, training, distributed and docs dependencies (pin, PyTorch, onnxruntime, Ray, mkdocs-material),
# built with Cargo's `ci` profile (release code without LTO and with parallel codegen: minutes less to build;
# `make build` is what to time, and `nop bench` says which profile it runs on).
build-test: $(STAMP)
	$(VENV)/bin/maturin develop --profile ci -q --extras test,train,distributed,docs

demo: build
	$(VENV)/bin/nop demo

# The Rust tests of the neural predictors load onnxruntime from .venv; here a
# missing runtime fails them instead of skipping. --profile ci shares the
# dependencies maturin just built; --all-targets runs the unit and integration
# tests and every bench once (criterion's test mode).
test-rust: build-test
	NOP_REQUIRE_ONNXRUNTIME=1 cargo test --profile ci -p nop-core --all-targets

# NOP_REQUIRE_DISTRIBUTED=1: a missing Ray fails tests/test_distributed.py instead of skipping
# (a local Ray cluster of 2 CPUs, torchrun --nproc_per_node 2 on CPU). The test files run side by
# side in $(TEST_WORKERS) processes (pytest-xdist; a file's tests stay together, so its module
# fixtures are made once): every test is independent of the others' order and process.
TEST_WORKERS ?= 2
test-python: build-test
	NOP_REQUIRE_DISTRIBUTED=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# Formatting, lints (warnings are errors), the package's types (mypy, pyproject's [tool.mypy]), the .pyi stubs against the extension, the docs
# site (mkdocs --strict: a broken link, a missing page or a generated table that fails is an
# error; into the git-ignored site/, a few seconds) and nop-core's rustdoc with warnings as errors.
lint: build-test
	cargo fmt --all --check
	cargo clippy --profile ci --workspace --all-targets -q -- -D warnings
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/ruff check .
	$(PY) -m mypy python/nop
	$(PY) -m mypy.stubtest nop._core
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict -q -d site
	RUSTDOCFLAGS="-D warnings" cargo doc --profile ci -p nop-core --no-deps -q

# The docs site into site/ (open site/index.html); `mkdocs serve` for live editing.
docs: build-test
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict -d site

# The generated pages: first the JSON the commands wrote under out/ (nop demo's results.json)
# is copied to docs/results/data/ (commit it), then every page with a generated table is
# expanded into out/docs-pages/ for reading; the site generates them itself on every build.
docs-results: build-test
	$(PY) scripts/docs_results.py --collect --out out/docs-pages

test: lint test-rust test-python

bench:
	cargo bench -p nop-core

clean:
	rm -rf $(VENV) target out site

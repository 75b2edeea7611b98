# nop: two entry points for a fresh machine, `make demo` and `make test`.
# Everything lives in .venv at the root; the Rust extension is built with maturin.

VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.deps-installed
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(abspath $(VENV))/bin:$(PATH)

.PHONY: setup build build-test demo lint docs docs-results test test-rust test-python bench clean c-lib c-header install-c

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
	cargo test --profile ci -p nop-c --all-targets

# The C ABI (crates/nop-c): libnop.a and libnop.so in target/$(C_PROFILE)/, with a pkg-config file
# for this tree in target/$(C_PROFILE)/pkgconfig/nop.pc (the header: crates/nop-c/include/nop.h).
# `PKG_CONFIG_PATH=target/ci/pkgconfig pkg-config --cflags --libs nop`; `make install-c PREFIX=...`
# installs the libraries, the header and nop.pc under PREFIX (default /usr/local).
C_PROFILE ?= ci
C_LIB_DIR := $(abspath target/$(C_PROFILE))
NOP_VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -n 1)
PREFIX ?= /usr/local
define nop_pc
	mkdir -p $(dir $(2))
	sed -e 's|@PREFIX@|$(1)|' -e 's|@LIBDIR@|$(3)|' -e 's|@INCLUDEDIR@|$(4)|' -e 's|@VERSION@|$(NOP_VERSION)|' \
		crates/nop-c/nop.pc.in > $(2).tmp && mv $(2).tmp $(2)
endef

c-lib:
	cargo build --profile $(C_PROFILE) -p nop-c
	$(call nop_pc,$(C_LIB_DIR),$(C_LIB_DIR)/pkgconfig/nop.pc,$(C_LIB_DIR),$(abspath crates/nop-c/include))

# Rewrite crates/nop-c/include/nop.h from the crate (`make lint` checks it is current).
c-header:
	cargo test --profile ci -p nop-c --features regen --test header

install-c: c-lib
	install -d $(DESTDIR)$(PREFIX)/lib/pkgconfig $(DESTDIR)$(PREFIX)/include
	install -m 644 $(C_LIB_DIR)/libnop.a $(DESTDIR)$(PREFIX)/lib/
	install -m 755 $(C_LIB_DIR)/libnop.so $(DESTDIR)$(PREFIX)/lib/
	install -m 644 crates/nop-c/include/nop.h $(DESTDIR)$(PREFIX)/include/
	$(call nop_pc,$(PREFIX),$(DESTDIR)$(PREFIX)/lib/pkgconfig/nop.pc,$${prefix}/lib,$${prefix}/include)

# NOP_REQUIRE_DISTRIBUTED=1: a missing Ray fails tests/test_distributed.py instead of skipping
# (a local Ray cluster of 2 CPUs, torchrun --nproc_per_node 2 on CPU). The test files run side by
# side in $(TEST_WORKERS) processes (pytest-xdist; a file's tests stay together, so its module
# fixtures are made once): every test is independent of the others' order and process.
TEST_WORKERS ?= 2
# NOP_REQUIRE_C_ABI=1: tests/test_c_abi.py builds the C++ example against `make c-lib`'s libraries
# with g++ and fails (instead of skipping) when they or the compiler are missing.
test-python: build-test c-lib
	NOP_REQUIRE_C_ABI=1 NOP_REQUIRE_DISTRIBUTED=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# Formatting, lints (warnings are errors), the package's types (mypy, pyproject's [tool.mypy]), the .pyi stubs against the extension, the docs
# site (mkdocs --strict: a broken link, a missing page or a generated table that fails is an
# error; into the git-ignored site/, a few seconds) and nop-core's rustdoc with warnings as errors.
lint: build-test
	cargo fmt --all --check
	cargo clippy --profile ci --workspace --all-targets -q -- -D warnings
	cargo test --profile ci -p nop-c --test header -q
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
	$(PY) scripts/docs_results.py --collect --figures --out out/docs-pages

test: lint test-rust test-python

bench:
	cargo bench -p nop-core

clean:
	rm -rf $(VENV) target out site

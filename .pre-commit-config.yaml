# The lint of `make lint`, as git hooks (`pre-commit install`). Every hook is local: it runs
# the repository's own tools (.venv's ruff and mypy, the toolchain's cargo), so installing the
# hooks downloads nothing. The docs build and rustdoc stay in `make lint` (slower, whole-tree).
repos:
  - repo: local
    hooks:
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy python/nop
        entry: .venv/bin/python -m mypy python/nop
        language: system
        pass_filenames: false
        files: ^(python/|pyproject\.toml$)
      - id: stubtest
        name: mypy.stubtest nop._core
        entry: .venv/bin/python -m mypy.stubtest nop._core
        language: system
        pass_filenames: false
        files: ^(python/nop/_core\.pyi$|crates/nop-py/)
      - id: cargo-fmt
        name: cargo fmt --check
        entry: cargo fmt --all --check
        language: system
        pass_filenames: false
        types: [rust]
      - id: cargo-clippy
        name: cargo clippy (warnings are errors)
        entry: cargo clippy --release --workspace --all-targets -q -- -D warnings
        language: system
        pass_filenames: false
        types: [rust]

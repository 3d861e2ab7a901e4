#!/usr/bin/env bash
# Runs every uw test (Rust and Python) on a fresh or warm machine; installs what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/uw-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH" VIRTUAL_ENV="$PWD/.venv"
# Habits first, they are fast: formatting and lints of the Rust and the Python (issue 23).
echo "== rustfmt, ruff, mypy" >&2
cargo fmt --all --check
.venv/bin/ruff format --check python tests/python benches scripts
.venv/bin/ruff check python tests/python benches scripts
.venv/bin/python -m mypy
echo "== clippy" >&2
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo test" >&2
cargo test --workspace --locked
echo "== pytest" >&2
.venv/bin/python -m pytest -q

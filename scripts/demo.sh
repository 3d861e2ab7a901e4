#!/usr/bin/env bash
# Runs uw's main job on a built-in default scene; builds what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo run --release --locked -q -p uw-recon -- demo "$@"

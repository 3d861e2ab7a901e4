#!/usr/bin/env bash
# Runs uw's main job on a built-in default scene; builds what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."
# wgpu's Vulkan loader wants a runtime dir (the demo's networks may run on lavapipe).
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/uw-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
cargo run --release --locked -q -p uw-recon -- demo "$@"

#!/usr/bin/env bash
# One-time (idempotent) set-up of a fresh machine for uw: system packages, a Python virtualenv
# with the test and runtime dependencies, and the `uwcore` extension built into it.
# Safe to run again; it only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

# Software Vulkan (lavapipe) for uw-gpu; a real GPU driver, if present, is used instead.
apt_pkgs=(mesa-vulkan-drivers libvulkan1)
missing=()
for p in "${apt_pkgs[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}" >&2
  sudo_cmd=""
  [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# Python virtualenv (maturin develop needs one).
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv" >&2
  python3 -m venv .venv
fi
# The stamp is every requirements file requirements.txt includes, so a change to any reinstalls.
stamp=.venv/.requirements.stamp
reqs=$(cat python/requirements.txt python/requirements-server.txt)
if [ ! -f "$stamp" ] || [ "$reqs" != "$(cat "$stamp")" ]; then
  echo "setup: installing python/requirements.txt" >&2
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r python/requirements.txt
  printf '%s' "$reqs" > "$stamp"
fi

# Build the extension into the virtualenv (incremental after the first time).
echo "setup: building uwcore (maturin develop)" >&2
VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH" .venv/bin/maturin develop -q

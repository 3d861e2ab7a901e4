#!/usr/bin/env bash
# One-time (idempotent) set-up of a fresh machine for uw: system packages, a Python virtualenv
# with the test and runtime dependencies, and the `uwcore` extension built into it.
# Safe to run again; it only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

# The formatter and the linter that scripts/test.sh runs first (rustup's default profile has them).
cargo fmt --version >/dev/null 2>&1 || rustup component add rustfmt
cargo clippy --version >/dev/null 2>&1 || rustup component add clippy

# Software Vulkan (lavapipe) for uw-gpu; a real GPU driver, if present, is used instead.
# strace: the server's power-cut test records its file calls (benches/serve_powercut.py).
apt_pkgs=(mesa-vulkan-drivers libvulkan1 strace)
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

# Opt-in, Debian 12 only: lavapipe from bookworm-backports (Mesa 25.0.7 instead of 22.3.6; see
# crates/uw-gpu/README.md, "Mesa 25"). `UW_MESA_BACKPORTS=1 ./scripts/setup.sh` adds the
# bookworm-backports source (if none is configured) and upgrades mesa-vulkan-drivers and the
# three packages it needs newer (libdrm2, libdrm-amdgpu1, libdrm-common), about 11.5 MB;
# nothing else comes from backports. It makes the cost volume ~3x faster per CPU-second and
# storage loads 4-19x cheaper, but the conv layers only 1.0-1.9x (goal 1 of issue 12 stays missed);
# CI keeps Mesa 22. Undo: `apt-get install --allow-downgrades mesa-vulkan-drivers/bookworm`.
if [ "${UW_MESA_BACKPORTS:-0}" = 1 ]; then
  os_id=$(. /etc/os-release 2>/dev/null && echo "${ID:-}-${VERSION_ID:-}")
  if [ "$os_id" != "debian-12" ]; then
    echo "setup: UW_MESA_BACKPORTS=1 applies to Debian 12 only (this is ${os_id:-unknown}); skipped" >&2
  elif dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | grep -q '~bpo12'; then
    echo "setup: mesa-vulkan-drivers from bookworm-backports already installed" >&2
  else
    echo "setup: installing mesa-vulkan-drivers from bookworm-backports (UW_MESA_BACKPORTS=1)" >&2
    sudo_cmd=""
    [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
    if ! grep -Eqs '^[^#]*bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/*.list \
      /etc/apt/sources.list.d/*.sources; then
      printf '%s\n' 'Types: deb' 'URIs: http://deb.debian.org/debian' 'Suites: bookworm-backports' \
        'Components: main' 'Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg' |
        $sudo_cmd tee /etc/apt/sources.list.d/uw-bookworm-backports.sources >/dev/null
    fi
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends \
      mesa-vulkan-drivers/bookworm-backports
  fi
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
  .venv/bin/python -m pip install -q --no-cache-dir -r python/requirements.txt
  printf '%s' "$reqs" > "$stamp"
fi
# Training dependencies (torch, onnx, matplotlib): the training package and its tests need them.
# torch from PyPI is the CUDA build, about 3 GB to download (minutes) the first time.
train_stamp=.venv/.requirements-train.stamp
if [ ! -f "$train_stamp" ] || ! cat python/requirements.txt python/requirements-train.txt | cmp -s - "$train_stamp"; then
  echo "setup: installing python/requirements-train.txt (torch: about 3 GB the first time)" >&2
  # --no-cache-dir: pip's cache would keep another ~3 GB of wheels on disk.
  .venv/bin/python -m pip install -q --no-cache-dir -r python/requirements-train.txt
  # triton (1 GB) only serves torch.compile and GPU kernels, which uw never uses; `import torch`,
  # training and export work without it (checked with torch 2.16: the training tests pass).
  # Removing it keeps a CI machine's disk use down (the venv is ~6.3 GB with it, ~5.3 without).
  if .venv/bin/python -m pip show -q triton >/dev/null 2>&1; then
    .venv/bin/python -m pip uninstall -q -y triton
  fi
  cat python/requirements.txt python/requirements-train.txt > "$train_stamp"
fi

# Build the extension into the virtualenv (incremental after the first time).
echo "setup: building uwcore (maturin develop)" >&2
VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH" .venv/bin/maturin develop -q

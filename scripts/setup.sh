#!/usr/bin/env bash
# Idempotent set-up for peerrl on a fresh Debian machine: the system packages the build and the
# plots need, then the Rust build itself. Safe to run again: it installs only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
# plotters draws text through fontconfig + freetype and needs a font to draw with.
for pkg in pkg-config libfontconfig1-dev libfreetype-dev fonts-dejavu-core; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]}"
  sudo_cmd=""
  [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${need_apt[@]}"
fi

command -v cargo >/dev/null || { echo "setup: cargo (Rust 1.95 or newer) is required" >&2; exit 1; }
cargo build --release --locked -p peerrl-cli

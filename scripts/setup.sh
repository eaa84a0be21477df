#!/usr/bin/env bash
# Idempotent set-up for peerrl on a fresh Debian machine: the system packages the build and the
# plots need, the Python environment `.venv` that holds MuJoCo and Gymnasium, then the Rust build
# itself. Safe to run again: it installs only what is missing, and a second run takes seconds.
#
# `.venv` holds the pinned MuJoCo wheel, whose shared library the Rust build links to, and
# Gymnasium and Gymnasium-Robotics, whose model files the MuJoCo environments load and whose
# environments the bit-identity tests compare against. Three links inside it are what cargo
# reads (see `.cargo/config.toml`): `.venv/mujoco-lib/` (the library, under the names the linker
# and the loader look for), `.venv/gymnasium-assets` and `.venv/gymnasium-robotics-assets` (the
# model XML directories).
#
# `scripts/setup.sh python` (what `make python` and `make test` run) also builds the `peerrl`
# Python module (crates/peerrl-py: the Rust part and python/peerrl) as an abi3 wheel with maturin
# and installs it into `.venv`, unless `.venv` holds that wheel's files already: cargo rebuilds
# only what changed, so a second run takes seconds.
#
# `scripts/setup.sh bench-reference` also installs PyTorch into `.venv` for the reference
# implementation the benchmarks compare against (bench/reference/); it is large and no test
# needs it, so only `make bench-reference` and `make bench` ask for it.
set -euo pipefail
cd "$(dirname "$0")/.."

MUJOCO_VERSION=3.17.0
TORCH_VERSION=2.15.0
# bench/reference/: PyTorch, SciPy's cKDTree for the peer search, matplotlib for the figures.
REFERENCE_PYTHON_PACKAGES=("torch==$TORCH_VERSION" "scipy==1.17.1" "matplotlib==3.11.2")
# gymnasium-robotics carries the AntMaze and Adroit models, which peerrl's Rust environments read.
PINNED_PYTHON_PACKAGES=("mujoco==$MUJOCO_VERSION" "gymnasium[mujoco]==1.4.0" "gymnasium-robotics==1.4.2" "h5py==3.16.0" "numpy==2.4.6")
# python/tests/: pytest; maturin builds the `peerrl` module; TensorBoard, ONNX Runtime, onnx and
# safetensors read back what peerrl writes.
PINNED_PYTHON_PACKAGES+=("pytest==9.2.0" "maturin==1.16.0" "tensorboard==2.22.0" "onnxruntime==1.32.0" "onnx==1.23.2" "safetensors==0.8.0")

need_apt=()
# plotters draws text through fontconfig + freetype and needs a font to draw with.
for pkg in pkg-config libfontconfig1-dev libfreetype-dev fonts-dejavu-core; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
# Debian's python3 makes virtual environments only with python3-venv installed.
python3 -c "import venv, ensurepip" >/dev/null 2>&1 || need_apt+=(python3 python3-venv)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]}"
  sudo_cmd=""
  [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${need_apt[@]}"
fi

# venv_is_current PIN...: whether .venv holds each package at its pinned version.
venv_is_current() {
  [ -x .venv/bin/python ] && .venv/bin/python - "$@" <<'PY' >/dev/null 2>&1
import sys
from importlib.metadata import version
for pin in sys.argv[1:]:
    name, wanted = pin.split("==")
    assert version(name.split("[")[0]) == wanted, pin
PY
}
if ! venv_is_current "${PINNED_PYTHON_PACKAGES[@]}"; then
  echo "setup: installing ${PINNED_PYTHON_PACKAGES[*]} into .venv"
  [ -x .venv/bin/python ] || python3 -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check "${PINNED_PYTHON_PACKAGES[@]}"
fi

site_packages="$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
mujoco_library="$site_packages/mujoco/libmujoco.so.$MUJOCO_VERSION"
gymnasium_assets="$site_packages/gymnasium/envs/mujoco/assets"
[ -f "$mujoco_library" ] || { echo "setup: $mujoco_library is missing from the mujoco wheel" >&2; exit 1; }
robotics_assets="$site_packages/gymnasium_robotics/envs/assets"
[ -f "$gymnasium_assets/hopper.xml" ] || { echo "setup: $gymnasium_assets/hopper.xml is missing" >&2; exit 1; }
[ -f "$robotics_assets/adroit_hand/adroit_pen.xml" ] || { echo "setup: $robotics_assets/adroit_hand/adroit_pen.xml is missing" >&2; exit 1; }
# The linker looks for libmujoco.so; the loader looks for the library's soname.
mkdir -p .venv/mujoco-lib
ln -sfn "$mujoco_library" .venv/mujoco-lib/libmujoco.so
ln -sfn "$mujoco_library" ".venv/mujoco-lib/libmujoco.so.$MUJOCO_VERSION"
ln -sfn "$gymnasium_assets" .venv/gymnasium-assets
ln -sfn "$robotics_assets" .venv/gymnasium-robotics-assets

if [ "${1:-}" = bench-reference ] && ! venv_is_current "${REFERENCE_PYTHON_PACKAGES[@]}"; then
  echo "setup: installing ${REFERENCE_PYTHON_PACKAGES[*]} into .venv (for bench/reference/)"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check "${REFERENCE_PYTHON_PACKAGES[@]}"
fi

command -v cargo >/dev/null || { echo "setup: cargo (Rust 1.95 or newer) is required" >&2; exit 1; }
cargo build --release --locked -p peerrl-cli --features mujoco

# wheel_is_installed WHEEL: whether .venv's `peerrl` package holds each file of WHEEL's as it is.
wheel_is_installed() {
  .venv/bin/python - "$1" <<'PY' >/dev/null 2>&1
import sys, sysconfig, zipfile
from pathlib import Path
site_packages = Path(sysconfig.get_paths()["platlib"])
with zipfile.ZipFile(sys.argv[1]) as wheel:
    for name in wheel.namelist():
        if name.startswith("peerrl/"):
            assert (site_packages / name).read_bytes() == wheel.read(name), name
PY
}
if [ "${1:-}" = python ]; then
  wheels=target/wheels
  .venv/bin/maturin build --release --locked --features mujoco -m crates/peerrl-py/Cargo.toml \
    -i .venv/bin/python -o "$wheels"
  wheel="$(ls -t "$wheels"/peerrl-*.whl | head -n 1)"
  if ! wheel_is_installed "$wheel"; then
    echo "setup: installing $wheel into .venv"
    .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps \
      --force-reinstall "$wheel"
  fi
fi

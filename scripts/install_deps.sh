#!/usr/bin/env bash
# Installs the Debian 12 packages nanotune builds against, when any is missing.
set -euo pipefail
packages=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libopencv-dev libceres-dev
  liblcm-dev liblcm-bin liblcm-java libglib2.0-dev default-jre-headless
  libonnx-dev libprotobuf-dev protobuf-compiler
  libgtest-dev libgmock-dev
  libcli11-dev nlohmann-json3-dev
  libssl-dev openmpi-bin libopenmpi-dev
  python3  # the layering check; the Python client's signing test
  python3-venv  # the Crazyflie bridge tests pip-install cflib into a venv (build/crazyflie_venv)
  zlib1g-dev binutils  # quant: CRC-32 of the .ntq file; objdump for the no-float test
  clang libclang-rt-14-dev libomp-14-dev  # clang, libFuzzer, sanitizer runtimes, OpenMP: scripts/fuzz.sh
  systemd openjdk-17-jdk-headless  # systemd-analyze verify of the daemon's unit; javac for lcm-spy's nanotune-msgs.jar
  g++-riscv64-linux-gnu qemu-user  # scripts/riscv_check.sh: the integer trainer on rv64 (no F/D), run under qemu-riscv64
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "nanotune: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

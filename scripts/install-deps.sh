#!/usr/bin/env bash
# Installs the Debian packages the build and the tests need (Debian 12 / Ubuntu 24.04).
# Only what is missing is installed; nothing is downloaded outside the package manager. Further
# packages may be named as arguments (scripts/test-sanitizers.sh adds Clang and its runtimes).
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  libhdf5-dev zlib1g-dev libeigen3-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libbenchmark-dev
  libopenmpi-dev openmpi-bin
)
packages+=("$@")

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-deps: missing packages (${missing[*]}) and no apt-get on this machine" >&2
  exit 1
fi

sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
echo "install-deps: installing ${missing[*]}"
$sudo apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"

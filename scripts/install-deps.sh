#!/usr/bin/env bash
# Installs what hpreach needs to build and test on Debian 12, and only what is missing.
# Uses sudo when not root. Safe to run again: it does nothing when everything is there.
set -euo pipefail

packages=(
  build-essential pkg-config
  clang libclang-dev          # bindgen for the opencv crate (clang-runtime)
  libopencv-dev               # Debian's OpenCV 4.6: calib3d, imgproc, videoio, imgcodecs
  libopencv-contrib-dev       # its contrib modules: aruco (the tag target); libopencv-dev pulls it too
  python3 python3-venv python3-pip   # the ur-rtde acceptance test runs in a virtual environment
  systemd                     # systemd-analyze verify of the unit files
  dpkg-dev binutils           # the Debian package: dpkg-shlibdeps, strip, readelf
  fonts-dejavu-core           # the text of the plots (hpctl journal plot, calibration charts)
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if ((${#missing[@]})); then
  echo "install-deps: installing ${missing[*]}" >&2
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || { echo "install-deps: not root and no sudo; install: ${missing[*]}" >&2; exit 1; }
    sudo="sudo"
  fi
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

if ! command -v cargo >/dev/null; then
  echo "install-deps: no Rust toolchain (cargo) on PATH; install one with rustup first" >&2
  exit 1
fi

#!/usr/bin/env bash
# Installs cmc's build dependencies from Debian packages (Debian 12), when they are missing.
# Run as root (or with sudo available). Safe to run again: it only installs what is absent.
set -euo pipefail
packages=(cmake g++ make pkg-config libeigen3-dev libnlopt-cxx-dev catch2 libbenchmark-dev
          nlohmann-json3-dev coinor-libipopt-dev liburdfdom-dev python3 python3-matplotlib)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

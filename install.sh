#!/usr/bin/env bash
# Installs everything DeepAO-GL needs on a fresh Debian 12 machine (as root, or with sudo):
# Mesa (EGL + OSMesa, llvmpipe), Xvfb, libepoxy (for the C host), and the package with its
# training/test extras.
set -euo pipefail
cd "$(dirname "$0")"
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 xvfb libepoxy-dev libegl-dev make gcc pkg-config; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ "${#need[@]}" -gt 0 ]; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
python3 -m pip install -q --disable-pip-version-check -e ".[dev]"
# pyrender 0.1.45 pins PyOpenGL 3.1.0; OSMesa needs 3.1.10 (installed after, without deps).
python3 -m pip install -q --disable-pip-version-check --no-deps "PyOpenGL==3.1.10"

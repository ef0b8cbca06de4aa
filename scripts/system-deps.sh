#!/usr/bin/env bash
# Installs the Debian packages armforge needs when any is missing (called by `make install`).
# OSMesa/EGL for off-screen rendering; Redis and PostgreSQL servers for the integration tests;
# Chromium and its driver for the browser tests.
set -euo pipefail
packages=(libosmesa6 libegl1 libegl-mesa0 libgl1-mesa-dri redis-server postgresql chromium chromium-driver)
missing=()
for pkg in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "installing system packages: ${missing[*]}"
if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"

#!/usr/bin/env bash
# The Debian packages of the hardware-in-the-loop tests, as root (.ci/run runs it):
#   qemu-system-x86, linux-image-amd64, busybox-static  the QEMU guest with SocketCAN (tests/vm/)
#   can-utils                                           candump, for captures of a guest run
#   iproute2                                            network namespaces (tests/test_fleet_netns.py)
#   openssl                                             deploy/fleet-certificates.sh
#   systemd                                             the unit's tests in the guest
#   nodejs, npm                                         tests/node/ (the Foxglove protocol's client)
# Nothing is installed when all are there already. About a minute on a fresh Debian 12.
set -euo pipefail
packages=(qemu-system-x86 linux-image-amd64 busybox-static can-utils iproute2 openssl systemd)
# Node.js and npm for tests/node/install.sh, unless the machine has them (from elsewhere, newer).
command -v npm > /dev/null || packages+=(nodejs npm)
missing=()
for package in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0
if [[ $(id -u) -ne 0 ]]; then
    echo "install-packages.sh: needs root to install ${missing[*]}" >&2
    exit 1
fi
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
echo "install-packages.sh: installed ${missing[*]}"

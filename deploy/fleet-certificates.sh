#!/usr/bin/env bash
# Make the fleet's TLS certificates: one certificate authority, and one certificate per fleet
# member signed by it, valid for the member's name and LAN address (Zenoh checks the address it
# connects to against the certificate). Run it once, on the base station, then copy to each robot
# its own files plus the CA certificate (never the CA key):
#
#   deploy/fleet-certificates.sh --inventory deploy/inventory.toml OUT_DIR   # every member listed there
#   deploy/fleet-certificates.sh OUT_DIR NAME=IP [NAME=IP ...]                # or by hand
#   scp OUT_DIR/fleet-ca.pem OUT_DIR/NAME.pem OUT_DIR/NAME.key NAME:/etc/omniformation/tls/
#
# Existing files are kept (a second run adds only members that are new). Needs openssl, and for
# --inventory Python 3.11 (python3, or $PYTHON).
set -euo pipefail
usage="usage: $0 [--inventory FILE] OUT_DIR [NAME=IP ...]"
inventory=""
if [[ "${1:-}" == --inventory ]]; then
    inventory="${2:?--inventory needs the inventory file}"; shift 2
fi
if [[ $# -lt 1 || "$1" == -h || "$1" == --help ]] || [[ -z "$inventory" && $# -lt 2 ]]; then
    echo "$usage" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "fleet-certificates.sh: openssl not found" >&2; exit 1; }
out="$1"; shift
if [[ -n "$inventory" ]]; then
    source_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    listed="$(PYTHONPATH="$source_dir" "${PYTHON:-python3}" -m tools.inventory --inventory "$inventory" members)" \
        || exit 2  # omni-inventory said why, in one line
    # shellcheck disable=SC2206  # NAME=IP words, no spaces in them
    set -- $listed "$@"
fi
days=3650
mkdir -p "$out"
umask 077
if [[ ! -f "$out/fleet-ca.pem" ]]; then
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
        -subj "/CN=omniformation fleet CA" -keyout "$out/fleet-ca.key" -out "$out/fleet-ca.pem" 2>/dev/null
    echo "fleet-certificates.sh: made the fleet CA $out/fleet-ca.pem"
fi
for member in "$@"; do
    name="${member%%=*}"; address="${member#*=}"
    if [[ "$name" == "$member" || -z "$name" || -z "$address" ]]; then
        echo "fleet-certificates.sh: expected NAME=IP, got '$member'" >&2
        exit 2
    fi
    if [[ -f "$out/$name.pem" ]]; then
        echo "fleet-certificates.sh: kept $out/$name.pem"
        continue
    fi
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$name" \
        -keyout "$out/$name.key" -out "$out/$name.csr" 2>/dev/null
    openssl x509 -req -in "$out/$name.csr" -CA "$out/fleet-ca.pem" -CAkey "$out/fleet-ca.key" \
        -CAcreateserial -days "$days" -out "$out/$name.pem" \
        -extfile <(printf "subjectAltName=DNS:%s,IP:%s\nextendedKeyUsage=serverAuth,clientAuth\n" "$name" "$address") \
        2>/dev/null
    rm -f "$out/$name.csr"
    echo "fleet-certificates.sh: made $out/$name.pem for $name ($address)"
done
# The common names are the fleet's access control: the inventory lists them (omni-inventory puts
# them into every fleet file's [network.members]); a member added here by hand needs its entry there.
if [[ -z "$inventory" ]]; then
    echo "fleet-certificates.sh: add each new member to the fleet inventory (deploy/inventory.toml) as well"
fi

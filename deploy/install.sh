#!/usr/bin/env bash
# Install omniformation on a robot or a station: the virtual environment under /opt/omniformation,
# the package, and configuration made from the fleet inventory under /etc/omniformation
# (existing configuration is never overwritten); on a robot also the systemd units, the CAN
# interface and the system user.
#
#   sudo deploy/install.sh --robot NAME                # first install of robot NAME of deploy/inventory.toml
#   sudo deploy/install.sh --station NAME              # first install of an operator's station
#   sudo deploy/install.sh                             # update: package and units only
#   deploy/install.sh --prefix /tmp/stage --robot NAME # staging: everything under DIR
#   deploy/install.sh --dry-run ...                    # print what it would do
#
# Idempotent: a second run with the same source changes nothing (the package is reinstalled only
# when its source changed). Under --prefix no user is created and systemctl is not called.
set -euo pipefail

usage() {
    sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'
    echo
    echo "options: --robot NAME       a robot of the inventory (its [[robot]] name): its robot file and fleet file"
    echo "         --station NAME     a station of the inventory: omni-fleet finding its station file by default"
    echo "         --inventory FILE   the fleet inventory (default: deploy/inventory.toml)"
    echo "         --reconfigure      replace the configuration with the inventory's (the old kept as FILE.old)"
    echo "         --prefix DIR       install under DIR instead of /"
    echo "         --python PY        the Python (>= 3.11) that creates the environment (default python3)"
    echo "         --dry-run          print what would change, change nothing"
}

prefix="" robot="" station="" inventory="" python="python3" dry=0 reconfigure=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --prefix) prefix="${2:?--prefix needs a directory}"; shift 2 ;;
        --robot) robot="${2:?--robot needs the name of a robot of the inventory}"; shift 2 ;;
        --station) station="${2:?--station needs the name of a station of the inventory}"; shift 2 ;;
        --inventory) inventory="${2:?--inventory needs the inventory file}"; shift 2 ;;
        --python) python="${2:?--python needs an interpreter}"; shift 2 ;;
        --dry-run) dry=1; shift ;;
        --reconfigure) reconfigure=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "install.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done

source_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deploy="$source_dir/deploy"
inventory="${inventory:-$deploy/inventory.toml}"
root="${prefix%/}"
if [[ -n "$root" ]]; then
    root="$(realpath -m "$root")"
fi
opt="$root/opt/omniformation"
etc="$root/etc/omniformation"
units="$root/etc/systemd/system"
network="$root/etc/systemd/network"
user="omni"
changes=0

say() { echo "install.sh: $*"; }
fail() { echo "install.sh: $*" >&2; exit 1; }
# Run a command that changes the system, or print it under --dry-run.
act() {
    changes=$((changes + 1))
    if (( dry )); then say "would run: $*"; else "$@"; fi
}

if (( reconfigure )) && [[ -z "$robot" && -z "$station" ]]; then
    echo "install.sh: --reconfigure: say which robot (--robot NAME) or station (--station NAME) this is" >&2
    exit 2
fi
if [[ -n "$robot" && -n "$station" ]]; then
    echo "install.sh: --robot and --station: a computer is one robot or a station, not both" >&2
    exit 2
fi
command -v "$python" >/dev/null || fail "$python not found (install Python 3.11 or newer, or pass --python)"
"$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || fail "$python is older than Python 3.11"

# The configuration this computer gets, made from the inventory before anything is installed
# (a name that is not in it is refused here, in one line).
made="$(mktemp -d)"
trap 'rm -rf "$made"' EXIT
inventory_files() {  # robot NAME | station NAME
    local message
    if ! message="$(PYTHONPATH="$source_dir" "$python" -m tools.inventory --inventory "$inventory" "$@" --out "$made" 2>&1 >/dev/null)"; then
        echo "install.sh: --$1 $2: ${message#omni-inventory: }" >&2
        exit 2
    fi
}
if [[ -n "$robot" ]]; then inventory_files robot "$robot"; fi
if [[ -n "$station" ]]; then inventory_files station "$station"; fi
if [[ -z "$root" && $EUID -ne 0 && $dry -eq 0 ]]; then
    fail "installing into / needs root (sudo $0 ...), or stage it with --prefix DIR"
fi

# The file's text, with the installed locations put into units and configuration (they differ
# only under --prefix); scripts and documentation are copied as they are.
render() {
    case "$1" in
        *.sh|*.md) cat "$1" ;;
        *) sed -e "s#/opt/omniformation#$opt#g" -e "s#/etc/omniformation#$etc#g" "$1" ;;
    esac
}

# Install a file whose content we own (units, scripts): replaced when it differs.
put() {  # SOURCE DESTINATION MODE
    local text
    text="$(render "$1")"
    if [[ -f "$2" ]] && [[ "$(cat "$2")" == "$text" ]] && [[ "$(stat -c %a "$2")" == "$3" ]]; then
        return
    fi
    changes=$((changes + 1))
    if (( dry )); then say "would install $2"; return; fi
    say "install $2"
    mkdir -p "$(dirname "$2")"
    printf '%s\n' "$text" > "$2"
    chmod "$3" "$2"
}

# Install a configuration file only when there is none (the lab's edits are never overwritten),
# or with --reconfigure the inventory's over it, the one before kept as FILE.old.
put_once() {  # SOURCE DESTINATION MODE
    if [[ -e "$2" ]] && (( ! reconfigure )); then
        say "kept $2"
        return
    fi
    if [[ -e "$2" ]] && [[ "$(cat "$2")" != "$(render "$1")" ]]; then
        say "replace $2 (the one before: $2.old)"
        if (( ! dry )); then cp -p "$2" "$2.old"; fi
    fi
    put "$1" "$2" "$3"
}

# What this computer is: a station has a station file and no robot file.
if [[ -n "$station" ]] || { [[ -z "$robot" && -e "$etc/station.toml" && ! -e "$etc/robot.toml" ]]; }; then
    kind=station
else
    kind=robot
fi
if [[ "$kind" == robot && ! -e "$etc/robot.toml" && -z "$robot" ]]; then
    names="$(PYTHONPATH="$source_dir" "$python" -m tools.inventory --inventory "$inventory" names 2>/dev/null | tr '\n' ' ')"
    echo "install.sh: first install: say which robot this is: --robot NAME, one of: ${names% } (or --station NAME)" >&2
    exit 2
fi

# 1. The virtual environment and the package.
if [[ ! -x "$opt/bin/python" ]]; then
    say "create the virtual environment $opt"
    act "$python" -m venv "$opt"
fi
stamp="$(cd "$source_dir" && find pyproject.toml setup.py robot_agent drivers localization comms tools \
    -type f ! -path '*/__pycache__/*' ! -name '*.pyc' -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -c1-64)"
if [[ "$(cat "$opt/.source-sha256" 2>/dev/null)" != "$stamp" ]]; then
    say "install the package from $source_dir into $opt"
    act "$opt/bin/python" -m pip install --quiet --disable-pip-version-check "$source_dir"
    if (( ! dry )); then echo "$stamp" > "$opt/.source-sha256"; fi
else
    say "package up to date ($opt)"
fi
# The deployment files, beside the package (the unit's Documentation= points here).
for path in "$deploy"/README.md "$deploy"/*.sh "$deploy"/*.toml "$deploy"/systemd/* "$deploy"/templates/*; do
    mode=644; [[ "$path" == *.sh ]] && mode=755
    put "$path" "$opt/share/deploy/${path#"$deploy"/}" "$mode"
done

if [[ "$kind" == robot ]]; then
    # 2. The systemd units and the CAN interface.
    put "$deploy/systemd/omni-agent.service" "$units/omni-agent.service" 644
    put "$deploy/systemd/omni-can@.service" "$units/omni-can@.service" 644
    put "$deploy/systemd/80-can0.network" "$network/80-can0.network" 644
    put "$deploy/systemd/80-can.link" "$network/80-can.link" 644

    # 3. The system user, in the group that owns the camera: declared in a sysusers.d file, which
    # systemd-sysusers applies now and systemd at every boot (useradd where there is no systemd).
    sysusers="$root/etc/sysusers.d/omniformation.conf"
    put "$deploy/systemd/omniformation-sysusers.conf" "$sysusers" 644
    if [[ -n "$root" ]]; then
        say "skipped under --prefix: the system user '$user' (made by an install into /)"
    elif ! getent passwd "$user" >/dev/null || ! id -nG "$user" 2>/dev/null | grep -qw video; then
        if command -v systemd-sysusers >/dev/null; then
            say "create the system user $user in the group video ($sysusers)"
            act systemd-sysusers "$sysusers"
        else
            say "create the system user $user in the group video (useradd: no systemd-sysusers here)"
            getent passwd "$user" >/dev/null || act useradd --system --user-group --home-dir /var/lib/omniformation \
                --no-create-home --shell /usr/sbin/nologin "$user"
            getent group video >/dev/null && act usermod -aG video "$user"
        fi
    fi
else
    # 2. A station: omni-fleet (and its live view) with the station file by default, the layout.
    wrapper="#!/bin/sh
# omni-fleet with this station's configuration (deploy/install.sh --station): --config or
# \$OMNIFORMATION_CONFIG still choose another.
: \"\${OMNIFORMATION_CONFIG:=/etc/omniformation/station.toml}\"
export OMNIFORMATION_CONFIG
exec /opt/omniformation/bin/omni-fleet \"\$@\""
    put <(echo "$wrapper") "$root/usr/local/bin/omni-fleet" 755
    put <(printf '#!/bin/sh\n# omni-inventory of this station (deploy/install.sh --station)\nexec /opt/omniformation/bin/omni-inventory "$@"\n') \
        "$root/usr/local/bin/omni-inventory" 755
    put "$source_dir/docs/foxglove-layout.json" "$opt/share/foxglove-layout.json" 644
fi

# 4. Configuration from the inventory, never overwritten.
if [[ -n "$robot" ]]; then
    env_text="# More omni-agent options for omni-agent.service, split at spaces (e.g. --camera /dev/video2).
# Which robot this is (its id, role and formation slot) is robot.toml's [robot] id.
OPTIONS="
    put_once <(echo "$env_text") "$etc/agent.env" 644
    put_once "$made/robot.toml" "$etc/robot.toml" 644
    put_once "$made/fleet.toml" "$etc/fleet.toml" 644
fi
if [[ -n "$station" ]]; then
    put_once "$made/station.toml" "$etc/station.toml" 644
    put_once "$made/fleet.toml" "$etc/fleet.toml" 644
    put_once "$made/zenoh-router.json5" "$etc/zenoh-router.json5" 644
fi
if [[ ! -d "$etc/tls" ]]; then
    if [[ "$kind" == robot ]]; then
        say "create $etc/tls (put fleet-ca.pem and this robot's certificate and key there)"
    else
        say "create $etc/tls (put fleet-ca.pem and this station's certificate and key there)"
    fi
    act mkdir -p -m 750 "$etc/tls"
    if [[ -z "$root" && "$kind" == robot ]]; then act chgrp "$user" "$etc/tls"; fi
fi

# 5. systemd: load the units, start at boot (the operator starts the agent: deploy/README.md).
if [[ "$kind" == station ]]; then
    :  # nothing runs as a service on a station (zenohd, if it routes, is the lab's to start)
elif [[ -z "$root" ]] && [[ -d /run/systemd/system ]]; then
    if (( changes )); then act systemctl daemon-reload; fi
    systemctl is-enabled --quiet omni-agent.service 2>/dev/null || act systemctl enable omni-agent.service
    systemctl is-enabled --quiet systemd-networkd.service 2>/dev/null || act systemctl enable systemd-networkd.service
elif [[ -z "$root" ]]; then
    say "systemd is not running here: enable omni-agent.service and systemd-networkd on the robot"
fi

if (( changes == 0 )); then
    say "nothing to change"
elif (( dry )); then
    say "dry run: $changes change(s) not made"
else
    say "done: check the configuration with"
    if [[ "$kind" == robot ]]; then
        say "  $opt/bin/omni-agent --config $etc/robot.toml --check"
    else
        say "  $root/usr/local/bin/omni-fleet status --once"
    fi
fi

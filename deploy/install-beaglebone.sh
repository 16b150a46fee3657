#!/bin/sh
# Install deckland on the airborne BeagleBone Black (Debian 12 bookworm, armhf, Python 3.11), from a fresh image.
#
#   sudo sh deploy/install-beaglebone.sh [--dry-run] [--enable] deckland-<version>-py3-none-any.whl
#
# Run from a checkout (or the release tarball) of this repository: it takes deploy/requirements-air.txt,
# deploy/systemd/air/, deploy/config/air.toml, deploy/chrony/air.conf and deploy/sysctl/ from beside itself.
# --dry-run prints every command instead of running it; --enable also enables and starts the units.
#
# Python packages: PyPI has armv7 wheels for most of deploy/requirements-air.txt (eclipse-zenoh, pymavlink with
# fastcrc and lxml, pyserial, shtab, mcap); the others come from Debian or are built here. The two lists below are
# checked by tests/test_deploy_wheels.py against PyPI (`pip download --platform linux_armv7l --only-binary=:all:`), so
# a dependency that loses or never had an armv7 wheel fails CI instead of compiling for an hour on the board.
set -eu

# No armv7 wheel on PyPI, a Debian package instead (bookworm: numpy 1.24.2, lz4 4.0.2, zstandard 0.20.0).
# lz4 and zstandard are the mcap library's dependencies (the airborne recorder).
DEBIAN_PYTHON="python3-numpy python3-lz4 python3-zstandard"
# No armv7 wheel on PyPI and not in bookworm: built on the board from PyPI's source distribution (a C extension:
# gcc and python3-dev; msgspec takes about a minute on the BBB) -- or copy a wheel built once on another board.
BUILD_FROM_SOURCE="msgspec"

PREFIX="${PREFIX:-/opt/deckland}"
HERE="$(cd "$(dirname "$0")" && pwd)"
DRY=0
ENABLE=0
WHEEL=""
for a in "$@"; do
    case "$a" in
        --dry-run) DRY=1 ;;
        --enable) ENABLE=1 ;;
        -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
        -*) echo "unknown option $a" >&2; exit 2 ;;
        *) WHEEL="$a" ;;
    esac
done
if [ -z "$WHEEL" ]; then
    echo "usage: $0 [--dry-run] [--enable] deckland-<version>-py3-none-any.whl (build it with: python3 -m build --wheel)" >&2
    exit 2
fi
if [ "$DRY" = 0 ] && [ ! -f "$WHEEL" ]; then
    echo "$WHEEL: no such file" >&2
    exit 2
fi
if [ "$DRY" = 0 ] && [ "$(id -u)" != 0 ]; then
    echo "run as root (sudo)" >&2
    exit 2
fi

run() {
    if [ "$DRY" = 1 ]; then echo "+ $*"; else "$@"; fi
}

arch="$(dpkg --print-architecture 2>/dev/null || echo unknown)"
if [ "$arch" != armhf ]; then
    echo "note: this is $arch, not armhf: the wheels pip picks are this machine's" >&2
fi

# 1. Debian packages: Python, the packages PyPI has no armv7 wheel of, a compiler for the one built here, chrony.
run apt-get update
run apt-get install -y --no-install-recommends python3 python3-venv python3-dev gcc chrony $DEBIAN_PYTHON

# 2. The venv sees Debian's numpy/lz4/zstandard (--system-site-packages); everything else is a wheel from PyPI,
#    except BUILD_FROM_SOURCE. deckland itself last, without dependencies (they are all in place by then).
run python3 -m venv --system-site-packages "$PREFIX"
no_binary=$(echo "$BUILD_FROM_SOURCE" | tr ' ' ',')
run "$PREFIX/bin/pip" install --only-binary=:all: --no-binary="$no_binary" -r "$HERE/requirements-air.txt"
run "$PREFIX/bin/pip" install --no-deps "$WHEEL"
run "$PREFIX/bin/deckland" --help

# 3. The user the units run as, the state directory, the config (kept when present), chrony, the units.
if ! getent passwd deckland >/dev/null 2>&1; then
    run adduser --system --group --home /var/lib/deckland deckland
fi
run usermod -a -G dialout deckland   # the autopilot's UART (/dev/ttyO4)
run install -d -o root -g deckland -m 0750 /etc/deckland
run install -d -o deckland -g deckland -m 0700 /etc/deckland/tls
if [ ! -f /etc/deckland/deckland.toml ]; then
    run install -m 0640 -g deckland "$HERE/config/air.toml" /etc/deckland/deckland.toml
fi
if [ ! -f /etc/default/deckland ]; then
    if [ "$DRY" = 1 ]; then
        echo "+ write /etc/default/deckland (DECKLAND_AUTOPILOT, DECKLAND_ORIGIN)"
    else
        printf 'DECKLAND_AUTOPILOT=/dev/ttyO4\n# lat,lon,height of the RTK base\nDECKLAND_ORIGIN=\n' > /etc/default/deckland
    fi
fi
run install -m 0644 "$HERE/chrony/air.conf" /etc/chrony/chrony.conf
# small TCP buffers for the radio link (the file says why); applied now and at every boot
for f in "$HERE"/sysctl/*.conf; do
    run install -m 0644 "$f" /etc/sysctl.d/
    run sysctl -q -p "/etc/sysctl.d/$(basename "$f")"
done
for unit in "$HERE"/systemd/air/*.service; do
    run install -m 0644 "$unit" /etc/systemd/system/
done
run systemctl daemon-reload
if [ "$ENABLE" = 1 ]; then
    for unit in "$HERE"/systemd/air/*.service; do
        run systemctl enable --now "$(basename "$unit")"
    done
fi
echo "installed. Still to do by hand: the certificates in /etc/deckland/tls (deckland deploy certs, README" \
     "'Field deployment' step 2), vehicle and link address in /etc/deckland/deckland.toml, DECKLAND_ORIGIN in" \
     "/etc/default/deckland; then systemctl enable --now the units in deploy/systemd/air (or rerun with --enable)."

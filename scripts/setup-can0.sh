#!/bin/sh
# Bring up the rig's SocketCAN interface: classic CAN at 1 Mbit/s, automatic bus-off recovery,
# a transmit queue deep enough for a cycle's burst after a stall. Run as root (or with
# CAP_NET_ADMIN); idempotent. Used by scripts/mus-hil-can0.service; see docs/deploy.md.
#
#   scripts/setup-can0.sh [--dry-run] [DEVICE]        (DEVICE defaults to can0)
#
# Environment: BITRATE (1000000), RESTART_MS (100), TXQUEUELEN (1000), SAMPLE_POINT (0.875).
set -eu

dry_run=0
if [ "${1:-}" = "--dry-run" ]; then
    dry_run=1
    shift
fi
dev=${1:-can0}
bitrate=${BITRATE:-1000000}
# After bus-off the controller restarts on its own after this many ms; 0 would leave the bus
# down until someone runs `ip link set can0 type can restart`.
restart_ms=${RESTART_MS:-100}
# The kernel's default for CAN is 10 frames: at 1 kHz a cycle is 3 frames from us, so a 4 ms
# hiccup fills it and send() fails with ENOBUFS.
txqueuelen=${TXQUEUELEN:-1000}
sample_point=${SAMPLE_POINT:-0.875}   # CiA 301 recommendation for 1 Mbit/s

run() {
    echo "+ $*"
    if [ "$dry_run" -eq 0 ]; then
        "$@"
    fi
}

if [ "$dry_run" -eq 0 ] && ! ip link show "$dev" >/dev/null 2>&1; then
    echo "setup-can0: no interface $dev (is the CAN adapter plugged in and its driver loaded?)" >&2
    exit 1
fi
run ip link set "$dev" down
run ip link set "$dev" type can bitrate "$bitrate" sample-point "$sample_point" restart-ms "$restart_ms"
run ip link set "$dev" txqueuelen "$txqueuelen"
run ip link set "$dev" up
if [ "$dry_run" -eq 0 ]; then
    ip -details -statistics link show "$dev"
fi

#!/bin/sh
# Bring up the SocketCAN interface of the rotary axis drive (run by scanhead-can.service).
#   CAN_IF (can0)  CAN_BITRATE (500000, must match the drive)  CAN_RESTART_MS (100)
# restart-ms: after bus-off the kernel restarts the controller itself after this
# delay; the axis driver sees the bus-off/restart error frames, stops and
# latches a BusError, so a scan never silently continues over lost frames.
set -eu
IF=${CAN_IF:-can0}
BITRATE=${CAN_BITRATE:-500000}
RESTART_MS=${CAN_RESTART_MS:-100}
ip link set "$IF" down 2>/dev/null || true
ip link set "$IF" type can bitrate "$BITRATE" restart-ms "$RESTART_MS"
# Room for a burst of PDOs and SDOs without ENOBUFS on send.
ip link set "$IF" txqueuelen 128
ip link set "$IF" up
ip -details link show "$IF"

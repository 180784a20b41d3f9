"""``scanhead camera list`` and ``scanhead camera grab``: the service engineer's GenICam tools."""
from __future__ import annotations

import argparse
import sys


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("camera", help="GenICam cameras (GigE Vision, USB3 Vision) through Aravis",
                       description="List the GenICam cameras this PC reaches, or take one frame from one.")
    csub = p.add_subparsers(dest="camera_command", metavar="ACTION", required=True)
    ls = csub.add_parser("list", help="every GenICam camera found: vendor, model, serial, address")
    ls.add_argument("--address", action="append", default=[],
                    help="only ask at this GigE address (repeatable; no discovery broadcast)")
    ls.set_defaults(func=_list)
    g = csub.add_parser("grab", help="one software-triggered frame to a PNG")
    g.add_argument("--camera", required=True, help="a station camera's name (cam0) or a serial / user name")
    g.add_argument("--out", required=True, help="PNG file to write")
    g.add_argument("--exposure-us", type=float, help="exposure time (default: the station's, or the camera's)")
    g.add_argument("--address", default="", help="GigE address to open it at (default: the station's, or discovery)")
    g.add_argument("--station", default="grinder", help="station file whose [cameras.*.genicam] names the camera")
    g.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the frame")
    g.set_defaults(func=_grab)


def _list(args) -> int:
    from firmware_host.cameras.genicam_camera import list_devices

    try:
        devices = list_devices(tuple(args.address))
    except Exception as exc:  # AravisUnavailable: say what to install
        print(f"scanhead camera list: {exc}", file=sys.stderr)
        return 1
    print(f"{'vendor':<16} {'model':<20} {'serial':<16} {'address':<16} protocol")
    for d in devices:
        print(f"{d.vendor:<16} {d.model:<20} {d.serial:<16} {d.address:<16} {d.protocol}")
    if not devices:
        print("scanhead camera list: no GenICam camera found", file=sys.stderr)
    return 0


def _settings(args):
    """The station camera's settings with software trigger, or a bare serial's."""
    from dataclasses import replace

    from firmware_host.cameras.genicam_camera import GenicamSettings
    from scanner.controller.station_config import load_station

    settings = None
    try:
        cfg = load_station(args.station)
        if cfg.raw["cameras"].get(args.camera, {}).get("device") == "genicam":
            settings = cfg.genicam_settings(args.camera)
    except (OSError, ValueError):  # no such station here: the camera is named by serial
        pass
    settings = settings or GenicamSettings(id=args.camera)
    changes = {"trigger_source": "Software"}  # the service tool fires it itself, head or no head
    if args.address:
        changes["address"] = args.address
    if args.exposure_us is not None:
        changes["exposure_us"] = args.exposure_us
    return replace(settings, **changes)


def _grab(args) -> int:
    import cv2

    from firmware_host.cameras import CameraError, GenicamCamera

    try:
        cam = GenicamCamera(args.camera, _settings(args))
    except CameraError as exc:
        print(f"scanhead camera grab: {exc}", file=sys.stderr)
        return 1
    try:
        cam.arm()
        cam.software_trigger()
        frame = cam.grab(args.timeout)
        stats = cam.stats()
    except CameraError as exc:
        print(f"scanhead camera grab: {exc}", file=sys.stderr)
        return 1
    finally:
        cam.close()
    if not cv2.imwrite(args.out, frame):
        print(f"scanhead camera grab: cannot write {args.out}", file=sys.stderr)
        return 1
    print(f"{args.out}: {frame.shape[1]}x{frame.shape[0]} {cam.settings.pixel_format}, frame id "
          f"{cam.last_frame_id}, {stats}")
    return 0

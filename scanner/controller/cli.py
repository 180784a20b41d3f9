"""``scanhead scan`` (a scan driven as the NC drives it) and ``scanhead serve`` (the service)."""
from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import socket
import sys
import time
from pathlib import Path

from scanner.toml_schema import SchemaError

log = logging.getLogger("scanhead")


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scan", help="run one scan the way the NC runs it (--sim: on the machine twin)",
                       description="Start the service, play the NC over Modbus TCP on loopback: press start, "
                                   "follow the status, read the result with the handshake, acknowledge it.")
    p.add_argument("--sim", action="store_true", help="use the simulated grinder (profiles/stations/sim.toml)")
    p.add_argument("--station", help="station configuration (default: sim with --sim)")
    p.add_argument("--tool", help="twin tool preset or TOML file (simulated station only)")
    p.add_argument("--rig", help="twin rig preset (simulated station only)")
    p.add_argument("--seed", type=int, help="twin seed (simulated station only)")
    p.add_argument("--profile", type=int, default=1, help="tool-family profile number the NC sends (default 1)")
    p.add_argument("--out", help="data folder for the recorded scan and the result (default: the station's)")
    p.add_argument("--timeout", type=float, default=1800.0, help="give up after this many seconds")
    p.set_defaults(func=_scan)

    s = sub.add_parser("serve", help="run the scanhead service: NC link, controller, devices")
    s.add_argument("--station", required=True, help="station configuration TOML")
    s.set_defaults(func=_serve)


def _load(args) -> "StationConfig":
    from scanner.controller.station_config import load_station

    cfg = load_station(args.station or ("sim" if getattr(args, "sim", False) else "grinder"))
    raw = cfg.raw
    if getattr(args, "out", None):
        raw["scan"]["data_dir"] = args.out
    for key in ("tool", "rig", "seed"):
        value = getattr(args, key, None)
        if value is not None:
            if not cfg.simulated:
                raise SchemaError(str(cfg.source), f"sim.{key}", "--tool/--rig/--seed need a simulated station")
            raw["sim"][key] = value
    return cfg


def _run_reporting(coro, command: str) -> int:
    """Run; a device that cannot be opened or fails is one line on stderr, exit 1."""
    from firmware_host.cameras import CameraError
    from firmware_host.head import HeadError
    from machine_interface.axis import AxisError
    from machine_interface.nc import NcLinkError

    try:
        return asyncio.run(coro)
    except (AxisError, CameraError, HeadError, NcLinkError, OSError, SchemaError) as exc:
        print(f"scanhead {command}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _logging() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    for chatty in ("transitions", "canopen", "pymodbus", "can", "alembic"):  # their INFO is per message/callback/step
        logging.getLogger(chatty).setLevel(logging.WARNING)


def _scan(args) -> int:
    return _command(args, "scan", lambda cfg: _scan_async(cfg, args))


def _serve(args) -> int:
    return _command(args, "serve", _serve_async)


def _command(args, name: str, coroutine) -> int:
    """Load the station (exit 2 on a bad one), then run (exit 1 on a device error)."""
    _logging()
    try:
        cfg = _load(args)
    except (SchemaError, ValueError) as exc:
        print(f"scanhead {name}: {exc}", file=sys.stderr)
        return 2
    return _run_reporting(coroutine(cfg), name)


async def _scan_async(cfg, args) -> int:
    from machine_interface.nc.sim_nc import SimulatedNc
    from scanner.controller.service import running_service
    from scanner.controller.sim_machine import SimulatedMachine

    import contextlib

    port = _free_port()
    t0 = time.monotonic()
    with contextlib.ExitStack() as stack:
        world = stack.enter_context(SimulatedMachine(cfg)) if cfg.simulated else None
        async with running_service(cfg, world, nc_port=port if cfg.simulated else None) as service:
            host, port = service.nc.config.host, service.nc.config.port
            async with SimulatedNc(host, port, service.nc.config.unit_id) as nc:
                print(f"NC: connected to scanhead at {host}:{port}; pressing start (profile {args.profile})",
                      file=sys.stderr)
                await nc.command("start", profile_number=args.profile)
                last = [None]

                def show(st):
                    key = (st.state, int(st.progress_pct // 10))
                    if key != last[0]:
                        last[0] = key
                        print(f"NC: {time.monotonic() - t0:6.1f} s  state {st.state:<10} progress "
                              f"{st.progress_pct:5.1f} %  error {st.error_code}", file=sys.stderr)

                st = await nc.wait_state("done", "fault", "aborted", timeout_s=args.timeout, on_status=show)
                if st.state != "done":
                    print(f"scanhead scan: scan ended {st.state}, error code {st.error_code}: "
                          f"{service.controller.error_message}", file=sys.stderr)
                    return 1
                read = await nc.result()
                await nc.command("ack", ack_seq=read.seq)
                await nc.wait_state("idle", timeout_s=10)
    record = service.station.last_record
    result_path = Path(cfg.raw["scan"]["data_dir"]) / "results" / f"{record.folder.name}.json"
    _print_nc_view(read, result_path, record)
    return 0


def _print_nc_view(read, result_path: Path, record) -> None:
    v = read.values
    print(f"\nscan recorded: {record.folder} ({record.steps} steps, {record.seconds:.0f} s)")
    print(f"result:        {result_path}")
    print(f"\nwhat the NC read (result seq {read.seq}, {read.attempts} handshake attempt(s)):")
    print(f"  flutes {v.get('result.flutes')}  diameter {_f(v.get('tool.diameter_mm'))} mm  "
          f"runout {_f(v.get('tool.runout_mm'))} mm  helix {_f(v.get('tool.helix_deg'), 2)} deg")
    n = v.get("result.teeth_count") or 0
    print("  tooth  edge distance  rake    clearance  wedge   helix")
    for i in range(n):
        g = lambda k, d=3: _f(v.get(f"tooth{i}.{k}"), d)  # noqa: E731
        print(f"  {i:>5}  {g('edge_distance_mm'):>13}  {g('rake_deg', 2):>6}  {g('clearance_deg', 2):>9}  "
              f"{g('wedge_deg', 2):>6}  {g('helix_deg', 2):>6}")
    for strat in ("keep_length", "keep_diameter", "min_removal"):
        nd = v.get(f"{strat}.new_diameter_mm")
        if nd is None:
            continue
        depths = "  ".join(f"{_f(v.get(f'{strat}.tooth{i}.rake_depth_mm'))}/"
                           f"{_f(v.get(f'{strat}.tooth{i}.clearance_depth_mm'))}" for i in range(n))
        print(f"  {strat:<14} new diameter {_f(nd)} mm; rake/clearance depth per tooth (mm): {depths}")


def _f(x, digits: int = 3) -> str:
    return "null" if x is None else f"{x:.{digits}f}"


async def _serve_async(cfg) -> int:
    import contextlib

    from scanner.controller.service import running_service
    from scanner.controller.sim_machine import SimulatedMachine

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    with contextlib.ExitStack() as stack:
        world = stack.enter_context(SimulatedMachine(cfg)) if cfg.simulated else None
        async with running_service(cfg, world) as service:
            log.info("scanhead serving %s: NC link on %s %s", cfg.raw["name"], service.nc.config.transport,
                     f"{service.nc.config.host}:{service.nc.config.port}")
            async with contextlib.AsyncExitStack() as web_stack:
                if cfg.raw["web"]["enabled"]:
                    from scanner.web import running_web

                    web = await web_stack.enter_async_context(running_web(service))
                    print(f"scanhead serve: pages on {web.url}/ (service pages: {web.url}/service)", flush=True)
                    log.info("web pages on %s, history in %s", web.url, service.history.engine.url.render_as_string())
                await stop.wait()
            log.info("stopping: laser off, axis stopped")
    return 0

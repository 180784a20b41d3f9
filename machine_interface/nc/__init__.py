"""The NC link: Modbus registers the grinder NC reads and commands it writes.

See docs/nc_link.md (handshake, commands) and docs/nc_registers.md (the map).
Use from the controller, on its event loop::

    async def on_command(cmd: Command):          # short: queue a trigger, don't run the scan
        if cmd.kind == "start" and not profile_exists(cmd.profile_number):
            raise CommandRefused("unknown_profile")
        queue.put_nowait(cmd)

    server = NcServer(load_nc_config(), load_register_map(), on_command)
    await server.start()
    await server.set_status("scanning", progress_pct=40.0, scan_seq=12)
    seq = await server.publish_result(result_dict)   # regrind-result/1
    ...
    await server.stop()

``NcPushClient(load_push_config(), load_register_map())`` has the same
``set_status`` / ``publish_result`` / ``invalidate_result`` for NCs that
cannot poll.
"""
from .config import NcConfig, PushConfig, load_nc_config, load_push_config
from .errors import CommandRefused, NcLinkError, NcRejected, NcUnreachable, ResultDoesNotFit
from .push import NcPushClient
from .reader import ResultRead, read_result, read_words
from .register_map import STATES, Register, RegisterMap, load_register_map
from .server import Command, NcServer

__all__ = [
    "Command", "CommandRefused", "NcConfig", "NcLinkError", "NcPushClient", "NcRejected", "NcServer",
    "NcUnreachable", "PushConfig", "Register", "RegisterMap", "ResultDoesNotFit", "ResultRead", "STATES",
    "load_nc_config", "load_push_config", "load_register_map", "read_result", "read_words",
]

"""Generate docs/nc_registers.md from the register map.

    python -m machine_interface.nc.docgen > docs/nc_registers.md
    python -m machine_interface.nc.docgen --check docs/nc_registers.md   # exit 1 if stale
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .register_map import NULL_INT32, NULL_UINT16, Register, RegisterMap, load_register_map

__all__ = ["render_markdown", "main"]

_SECTIONS = (
    ("Commands (the NC writes)", lambda r: r.access == "rw"),
    ("Status", lambda r: r.name.startswith("status.")),
    ("Result header", lambda r: r.name.startswith("result.")),
    ("Results, float32", lambda r: r.type == "float32"),
    ("Results, scaled int32 copies", lambda r: r.type == "int32"),
    ("Results, quality words", lambda r: r.type == "uint16" and r.access == "r" and r.source is not None),
)


def _row(m: RegisterMap, r: Register) -> str:
    if r.enum:
        values = f"enum `{r.enum}`"
    elif r.access == "rw" or r.min is not None:
        values = f"{r.min}..{r.max}"
    else:
        values = ""
    scale = "" if r.scale is None else f"{r.scale:g}"
    return (f"| {r.address} | {40001 + r.address} | `{r.name}` | {r.type} | {r.unit} | {scale} | "
            f"{r.access.upper()} | {values} | {r.description} |")


def render_markdown(m: RegisterMap) -> str:
    """The register documentation for NC programmers, as Markdown."""
    out = [
        "# NC register map",
        "",
        f"Generated from `profiles/nc/registers.toml` (map version {m.version}) by "
        "`python -m machine_interface.nc.docgen`; do not edit by hand. The handshake and the "
        "command sequence are in [nc_link.md](nc_link.md).",
        "",
        "## Conventions",
        "",
        "- Holding registers; function codes 3 and 4 read the same registers, 6 and 16 write. "
        "Other function codes answer *illegal function*.",
        "- *Address* is the 0-based PDU address; *4xxxx* the 1-based reference many NCs use.",
        f"- 32-bit values take two registers, {'high' if m.word_order == 'big' else 'low'} word first "
        f"(word order `{m.word_order}`), bytes big-endian in each register (IEEE 754 float32, "
        "two's-complement int32).",
        f"- Every float32 result has a scaled int32 copy at address + {m.scaled_offset}: "
        "value = int32 x scale.",
        f"- **null** (not measured): float32 NaN (`0x7FC0 0x0000`), int32 copy {NULL_INT32} "
        f"(`0x8000 0x0000`), uint16 result {NULL_UINT16} (unless its row says otherwise: a quality word "
        "reads 0). Tooth slots beyond `result.teeth_count` "
        f"and strategies absent from `result.strategy_mask` are null. At most {m.max_teeth} teeth.",
        "- Writes outside the command registers answer *illegal data address*; values outside the "
        "listed range answer *illegal data value*; neither changes anything. Unlisted addresses "
        f"below {m.end} are reserved: they read 0. Reads from {m.end} on answer *illegal data address*.",
        "- Unit id: `unit_id` in `profiles/nc/server.toml`; over TCP 0 and 255 are answered as well, "
        "over RTU unit 0 is a broadcast (writes carried out, never answered). What the scanner does with "
        "every frame (other unit ids, malformed frames, pipelining, connections), the meaning of "
        "`status.progress` outside `scanning`, and the MEASURE routine: [nc_link.md](nc_link.md).",
        "",
    ]
    for title, pick in _SECTIONS:
        out += [f"## {title}", "",
                "| Address | 4xxxx | Name | Type | Unit | Scale | Access | Values | Description |",
                "| ---: | ---: | --- | --- | --- | --- | --- | --- | --- |"]
        out += [_row(m, r) for r in m.registers if pick(r)]
        out.append("")
    out += ["## Enumerations", ""]
    for name, table in m.enums.items():
        out += [f"`{name}`: " + ", ".join(f"{code} = `{n}`" for n, code in sorted(table.items(), key=lambda x: x[1])),
                ""]
    out += ["## Commands and the states that accept them", "",
            "A command in any other state is refused with `status.command_error` = "
            f"{m.code('command_error', 'not_allowed_in_state')} (`not_allowed_in_state`) and changes nothing.", "",
            "| Command | Code | Accepted in |", "| --- | ---: | --- |"]
    out += [f"| `{c}` | {m.code('command', c)} | {', '.join(f'`{s}`' for s in sorted(states, key=m.enums['state'].get))} |"
            for c, states in m.allowed_in.items()]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", help="register map TOML (default profiles/nc/registers.toml)")
    ap.add_argument("--check", metavar="MD", help="compare with this file instead of printing")
    args = ap.parse_args(argv)
    text = render_markdown(load_register_map(args.map))
    if args.check:
        if Path(args.check).read_text(encoding="utf-8") != text:
            print(f"{args.check} is stale: regenerate with python -m machine_interface.nc.docgen", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The documentation tables of ``hil/PROTOCOL.md``, generated from the layout.

:func:`layout_markdown` gives the byte table of every message type, :func:`budget_markdown`
the line budget at a few baud rates; ``python -m stewart.hil.protocol`` prints both.
"""

from __future__ import annotations

from collections.abc import Sequence

from stewart.hil.protocol.budget import line_budget
from stewart.hil.protocol.layout import C_TYPES, HEADER_SIZE, LAYOUT, Field
from stewart.hil.protocol.slip import framed_size


def _format_scale(f: Field) -> str:
    if f.bits:
        return "; ".join(f"bit {i}: `{name}`" for i, name in enumerate(f.bits))
    if f.scale_doc:
        return f"{f.unit + ', ' if f.unit and f.scale is not None else ''}{f.scale_doc}"
    return f.unit or "-"


def layout_markdown() -> str:
    """The byte table of every message type, as Markdown."""
    lines: list[str] = []
    for spec in LAYOUT:
        lines.append(f"### 0x{spec.type_id:02X} `{spec.name}` ({spec.direction}, "
                     f"{spec.size} bytes{', every tick' if spec.per_tick else ''})")
        lines.append("")
        lines.append("| offset | size | type | field | meaning | units / scale |")
        lines.append("|---:|---:|---|---|---|---|")
        lines.append(f"| 0 | 1 | uint8 | type | message type, 0x{spec.type_id:02X} | - |")
        lines.append("| 1 | 1 | uint8 | seq | sender's sequence number, wraps 255 -> 0 | - |")
        offset = HEADER_SIZE
        for f in spec.fields:
            ctype = C_TYPES[f.code] + (f"[{f.count}]" if f.count > 1 else "")
            lines.append(f"| {offset} | {f.size} | {ctype} | {f.name} | {f.meaning} | "
                         f"{_format_scale(f)} |")
            offset += f.size
        lines.append(f"| {offset} | 2 | uint16 BE | crc | CRC-16/CCITT-FALSE of bytes "
                     f"0..{offset - 1}, high byte first | - |")
        lines.append("")
    return "\n".join(lines)


def budget_markdown(bauds: Sequence[int] = (115200, 230400, 500000, 1000000),
                    rate_hz: float = 200.0) -> str:
    """The line budget table (bytes per message, time at each baud rate), as Markdown."""
    head = "| message | bytes | framed typical | framed worst | " + " | ".join(
        f"{b} baud: typical / worst [ms]" for b in bauds) + " |"
    lines = [head, "|---|---:|---:|---:|" + "---:|" * len(bauds)]

    def row(label: str, n_typ: int, n_worst: int, n: str) -> str:
        cells = [f"{n_typ * 10 / b * 1e3:.3f} / {n_worst * 10 / b * 1e3:.3f}" for b in bauds]
        return f"| {label} | {n} | {n_typ} | {n_worst} | " + " | ".join(cells) + " |"

    for spec in LAYOUT:
        lines.append(row(f"`{spec.name}` ({spec.direction})", framed_size(spec.size, "typical"),
                         framed_size(spec.size, "worst"), str(spec.size)))
    typ = line_budget(bauds[0], rate_hz=rate_hz, escaping="typical")
    worst = line_budget(bauds[0], rate_hz=rate_hz, escaping="worst")
    total_typ = typ.to_platform_bytes + typ.from_platform_bytes
    total_worst = worst.to_platform_bytes + worst.from_platform_bytes
    lines.append(row("**per tick, both ways**", total_typ, total_worst, "-"))
    period = 1e3 / rate_hz
    lines.append("")
    lines.append(f"Tick period at {rate_hz:g} Hz: {period:.3f} ms. Spare time per tick "
                 f"(period - line time, typical / worst): " + ", ".join(
                     f"{b} baud {period - total_typ * 1e4 / b:.3f} / "
                     f"{period - total_worst * 1e4 / b:.3f} ms" for b in bauds) + ".")
    return "\n".join(lines)

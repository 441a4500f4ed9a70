"""Render the generated tables of docs/can.md from their sources, or check them.

    render_doc.py [--check] [DOC]      (default DOC: docs/can.md)

Two blocks of the document are generated, each between ``<!-- BEGIN name -->`` and
``<!-- END name -->``:

* ``messages``: every message and signal of protocol/tauctl.dbc;
* ``parameters``: SetParam.Index, from the DBC's value table (index and name) and the handler's
  table in firmware/src/tau_can.c (type and tau_loop_cfg_t field).

Without --check the blocks are rewritten in place; with --check the script exits 1 and prints a
diff when the document differs (tests/host/test_can_protocol.py runs the check).
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from pathlib import Path

import cantools

__all__ = ["message_table", "parameter_table", "render"]

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "protocol" / "tauctl.dbc"
HANDLER = ROOT / "firmware" / "src" / "tau_can.c"
Q31 = 2.0**-31
TYPES = {"Q31": "Q31", "GAIN": "gain", "I32": "int32", "U32": "uint32", "U8": "uint8"}


def _db():
    return cantools.database.load_file(str(DBC))


def message_table(db=None) -> str:
    db = db or _db()
    rows = ["| cmd | message | from | DLC | signal | bits | type | scale | range | unit |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        head = f"| 0x{m.frame_id:02x} | {m.name} | {'/'.join(m.senders).lower()} | {m.length} "
        if not m.signals:
            rows.append(head + "| — | | | | | |")
            continue
        for i, s in enumerate(m.signals):
            typ = ("i" if s.is_signed else "u") + str(s.length)
            if s.scale == Q31:
                scale = "2^-31"
                rng = f"{round(s.minimum / Q31)}..{round(s.maximum / Q31)} raw"
            else:
                scale = f"{s.scale:g}"
                rng = f"{int(s.minimum)}..{int(s.maximum)}"
            if s.choices and len(s.choices) <= 8:
                rng += " (" + ", ".join(f"{int(k)} {v}" for k, v in sorted(s.choices.items())) + ")"
            elif s.choices:
                rng += " (parameter table)"
            cells = head if i == 0 else "| | | | "
            rows.append(cells + f"| {s.name} | {s.start}..{s.start + s.length - 1} | {typ} | "
                        f"{scale} | {rng} | {s.unit or ''} |")
    return "\n".join(rows) + "\n"


def handler_params() -> dict[str, tuple[str, str]]:
    """name -> (type, field) from the PARAM(...) lines of firmware/src/tau_can.c."""
    out = {}
    for name, typ, fld in re.findall(r"PARAM\((\w+), P_(\w+), ([^)]+)\)", HANDLER.read_text()):
        out[name.lower()] = (TYPES[typ], fld.strip())
    return out


def parameter_table(db=None) -> str:
    db = db or _db()
    idx = db.get_message_by_name("SetParam").get_signal_by_name("Index")
    table = handler_params()
    rows = ["| index | name | type | tau_loop_cfg_t field |", "|---|---|---|---|"]
    for k, v in sorted(idx.choices.items()):
        typ, fld = table.get(str(v), ("**missing in tau_can.c**", ""))
        rows.append(f"| {int(k)} | `{v}` | {typ} | `{fld}` |")
    return "\n".join(rows) + "\n"


def render(text: str) -> str:
    db = _db()
    for name, body in (("messages", message_table(db)), ("parameters", parameter_table(db))):
        pat = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(<!-- END {name} -->)", re.S)
        if not pat.search(text):
            raise SystemExit(f"render_doc: block {name!r} not found")
        text = pat.sub(lambda m, b=body: m.group(1) + b + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("doc", nargs="?", type=Path, default=ROOT / "docs" / "can.md")
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    old = args.doc.read_text()
    new = render(old)
    if args.check:
        if new != old:
            sys.stdout.writelines(difflib.unified_diff(old.splitlines(True), new.splitlines(True),
                                                       str(args.doc), "generated"))
            return 1
        return 0
    if new != old:
        args.doc.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())

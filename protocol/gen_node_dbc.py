"""The DBC of a whole bus: protocol/tauctl.dbc repeated for every node, so that cantools (and
other DBC tools: SavvyCAN, python-can's viewer, ...) decode any node's frames.

protocol/tauctl.dbc is the one source: it describes node 0 (identifier = command number), the C
codec is generated from it, and identifiers on the bus are ``node << 5 | command``. This writes
each of its messages once per node 0..63 with identifier ``node << 5 | command`` and the name
``<Message>_N<node>`` (``Heartbeat_N5``), same signals, senders, choices and comments; node 0
keeps its names (``Heartbeat``), so a tool reading node 0 sees the source DBC.

    python protocol/gen_node_dbc.py protocol/tauctl.dbc build/gen/can/tauctl_nodes.dbc
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
from pathlib import Path

import cantools
from cantools.database.can import Message

CMD_BITS = 5   # identifier = node << CMD_BITS | command (docs/can.md)
NODES = 64     # 6 node bits in an 11-bit identifier


def node_name(name: str, node: int) -> str:
    return name if node == 0 else f"{name}_N{node}"


def per_node(db: cantools.database.can.Database) -> cantools.database.can.Database:
    out = cantools.database.can.Database(nodes=copy.deepcopy(db.nodes), version=db.version,
                                         buses=copy.deepcopy(db.buses))
    for node in range(NODES):
        for m in db.messages:
            if m.frame_id >> CMD_BITS:
                raise ValueError(f"{m.name}: id {m.frame_id} is not a command number (< 32)")
            out.messages.append(Message(
                frame_id=(node << CMD_BITS) | m.frame_id, name=node_name(m.name, node),
                length=m.length, signals=copy.deepcopy(m.signals), comment=m.comment,
                senders=list(m.senders), send_type=m.send_type, cycle_time=m.cycle_time,
                is_extended_frame=m.is_extended_frame, strict=True))
    out.refresh()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dbc")
    ap.add_argument("out")
    a = ap.parse_args(argv)
    db = cantools.database.load_file(a.dbc, strict=True)
    text = per_node(db).as_dbc_string()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

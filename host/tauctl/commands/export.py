"""``tauctl export``: an LCM log as an MCAP file (JSON-schema channels from the .lcm types)."""

from __future__ import annotations

import argparse
import json

from . import _args as A

__all__ = ["add_subparser"]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="convert an LCM log to MCAP (Foxglove, Lichtblick, PlotJuggler)",
        description="Convert an LCM log (tauctl record or lcm-logger) into an MCAP file: one "
        "JSON-schema channel per tauctl type (schemas generated from protocol/lcm/*.lcm), log "
        "and publish times kept, other events kept byte for byte on 'lcm' channels, the "
        "scenario (and with --scenario its predicted sampled-data roots) in the metadata. "
        "See docs/lcm.md.",
    )
    p.add_argument("log", metavar="LOG")
    p.add_argument("--mcap", type=A.output, required=True, metavar="OUT.mcap",
                   help="the MCAP file to write (beside it, renamed when complete)")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="the run's scenario: its sampled-data roots go into the metadata")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"),
                   help="MCAP chunk compression (default zstd)")
    p.add_argument("--force", action="store_true", help="overwrite an existing OUT.mcap")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..mcap_export import export_mcap

    st = export_mcap(args.log, args.mcap, overwrite=args.force, scenario=args.scenario,
                     compression=args.compression)
    summary = {"mcap": st.path, "events": st.events, "json_messages": st.json_messages,
               "raw_messages": st.raw_messages, "channels": st.channels,
               "damaged_regions": len(st.damage), "seconds": round(st.seconds, 3)}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"exported {st.events} events ({st.json_messages} as JSON, {st.raw_messages} "
              f"raw) to {st.path} in {st.seconds:.2f} s")
        for d in st.damage:
            print(f"  {d.describe()}")
    return 0

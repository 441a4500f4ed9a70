"""Merge the per-step JSON fragments in build/bench.d into build/bench.json and print a summary."""

import json
import sys
from pathlib import Path


def main() -> int:
    src, dst = Path(sys.argv[1]), Path(sys.argv[2])
    merged: dict = {}
    for frag in sorted(src.glob("*.json")):
        data = json.loads(frag.read_text())
        for key, value in data.items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key].update(value)
            else:
                merged[key] = value
    from tauctl.output import write_text  # atomic, umask mode, /dev/null in place

    write_text(dst, json.dumps(merged, indent=2, sort_keys=True) + "\n", "bench.json")
    print(json.dumps(merged, indent=2, sort_keys=True))
    print(f"bench: wrote {dst}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

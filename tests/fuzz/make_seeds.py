"""Write the seed corpus of the tau_can fuzzer (tests/fuzz/corpus/can/) from the DBC.

Each seed is a record sequence in the format fuzz_tau_can.c reads: one valid frame of every
command, and a few sessions (configure, enable, feed, run periods, estop, clear). The fuzzer
starts from these instead of from nothing, so it reaches the deeper states (enabled, staged
parameters, faults) at once. Usage: make_seeds.py OUT_DIR
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import cantools

__all__ = ["seeds"]

DBC = Path(__file__).resolve().parents[2] / "protocol" / "tauctl.dbc"


def _frame(db, name: str, values: dict | None = None, *, node0: bool = False) -> bytes:
    m = db.get_message_by_name(name)
    data = m.encode(values or {}, scaling=False, strict=False) if m.signals else b""
    raw = m.frame_id | (0x4000 if node0 else 0)
    return bytes([0, raw & 0xFF, raw >> 8, len(data)]) + data


def _periods(n: int) -> bytes:
    return bytes([1, n - 1])


def seeds() -> dict[str, bytes]:
    db = cantools.database.load_file(str(DBC))
    f = lambda *a, **k: _frame(db, *a, **k)  # noqa: E731
    s: dict[str, bytes] = {}
    s["estop"] = f("Estop") + _periods(2)
    s["clear"] = f("ClearFaults")
    s["set_controller"] = f("SetController", {"Controller": 0, "Enable": 1})
    s["set_param"] = f("SetParam", {"Index": 32, "Shift": 31, "Mantissa": 1 << 30, "Commit": 1})
    s["set_link"] = f("SetLink", {"TelemetryDivider": 1, "WatchdogMs": 5})
    s["setpoint"] = f("Setpoint", {"Position": 1000, "Velocity": -1000})
    s["feed_forward"] = f("FeedForward", {"Output": 1 << 29})
    pd = b"".join(f("SetParam", {"Index": i, "Shift": sh, "Mantissa": m, "Commit": c})
                  for i, sh, m, c in ((32, 31, 1 << 30, 0), (33, 31, 1 << 29, 0),
                                      (34, 31, 1 << 30, 0), (35, 0, 3, 1)))
    s["session_pd"] = (pd + f("SetController", {"Controller": 1, "Enable": 1}) +
                       bytes([2]) + (1000).to_bytes(4, "little") + (0).to_bytes(4, "little") +
                       b"".join(f("Setpoint", {"Position": 0, "Velocity": 0}) + _periods(5)
                                for _ in range(4)) + f("Estop") + _periods(3) +
                       f("ClearFaults") + _periods(2))
    s["session_watchdog"] = (f("SetLink", {"TelemetryDivider": 2, "WatchdogMs": 3}) +
                             f("SetController", {"Controller": 0, "Enable": 1}) +
                             f("FeedForward", {"Output": 1 << 28}) + _periods(10) + bytes([3]) +
                             f("ClearFaults") + _periods(1))
    s["malformed"] = (f("Setpoint", {"Position": -(1 << 31), "Velocity": 0}) +
                      bytes([0, 0x07, 0x10, 0]) +           # RTR setpoint
                      bytes([0, 0x1F, 0x00, 9]) + bytes(8) +  # unknown command, dlc 9
                      bytes([0, 0x00, 0x00, 3, 1, 2, 3]) +    # estop with 3 bytes
                      f("Estop", node0=True) + _periods(2))
    return s


def main(argv: list[str]) -> int:
    out = Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, data in seeds().items():
        h = hashlib.sha1(data).hexdigest()[:12]
        (out / f"seed-{name}-{h}").write_bytes(data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

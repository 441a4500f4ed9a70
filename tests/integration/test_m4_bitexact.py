"""The native-vs-Cortex-M4 comparison tool (tools/bitexact/bxvec.py) fails on any difference.

`make bitexact-m4` trusts bxvec.compare to report a mismatch; these tests feed it output files
that differ from each other in one word, one init error, one record, and check that it does.
"""

import struct
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools" / "bitexact"))
import bxvec  # noqa: E402


def _write_out(path: Path, recs: list[tuple[str, int, np.ndarray]]) -> None:
    with open(path, "wb") as f:
        for label, err, out in recs:
            n_steps, n_out = out.shape
            f.write(struct.pack("<I", bxvec.OUT_MAGIC) + bxvec._name(label))
            f.write(struct.pack("<iII", err, n_out, n_steps))
            f.write(np.ascontiguousarray(out, "<i4").tobytes())


@pytest.fixture()
def run(tmp_path):
    rng = np.random.default_rng(3)
    inputs = [bxvec.Record("pd", "a", [1, 2], bxvec.mixed_i32(rng, 20).reshape(10, 2), 3),
              bxvec.Record("pd", "b", [1, 2], bxvec.mixed_i32(rng, 8).reshape(4, 2), 3)]
    bxvec.write_records(tmp_path / "in.bin", inputs)
    outs = [("a", 0, bxvec.mixed_i32(rng, 30).reshape(10, 3)), ("b", -2, np.zeros((0, 3)))]
    _write_out(tmp_path / "native.bin", outs)
    return tmp_path, outs


def test_identical_outputs_compare_equal(run, capsys):
    d, outs = run
    _write_out(d / "m4.bin", outs)
    assert bxvec.compare(d / "in.bin", d / "native.bin", d / "m4.bin") == 0
    assert "0 records differ" in capsys.readouterr().out


def test_one_flipped_bit_is_reported_with_its_step(run, capsys):
    d, outs = run
    bad = outs[0][2].copy()
    bad[7, 1] ^= 1
    _write_out(d / "m4.bin", [("a", 0, bad), outs[1]])
    assert bxvec.compare(d / "in.bin", d / "native.bin", d / "m4.bin") == 1
    assert "first at step 7 output 1" in capsys.readouterr().out


def test_different_init_errors_are_reported(run):
    d, outs = run
    _write_out(d / "m4.bin", [outs[0], ("b", -3, np.zeros((0, 3)))])
    assert bxvec.compare(d / "in.bin", d / "native.bin", d / "m4.bin") == 1


def test_a_missing_record_is_reported(run):
    d, outs = run
    _write_out(d / "m4.bin", outs[:1])
    assert bxvec.compare(d / "in.bin", d / "native.bin", d / "m4.bin") == 1


def test_truncated_output_raises(run):
    d, outs = run
    _write_out(d / "m4.bin", outs)
    data = (d / "m4.bin").read_bytes()
    (d / "m4.bin").write_bytes(data[:-4])
    with pytest.raises(ValueError):
        bxvec.read_outputs(d / "m4.bin")


def test_records_round_trip_shapes(tmp_path):
    rng = np.random.default_rng(5)
    recs = bxvec._delay(rng, 3, 5)
    bxvec.write_records(tmp_path / "in.bin", recs)
    got = bxvec.read_inputs(tmp_path / "in.bin")
    assert [(k, lab, n) for k, lab, n, _ in got] == [(r.kind, r.label, r.inputs.shape[0])
                                                      for r in recs]


def test_calibration_count_formula():
    # bx_case_calib.c: 8 instructions in calib_it, 2n + 2 in calib_loop(n) (n >= 1)
    inp = np.array([[0, 1], [5, 3], [-5, 0]], dtype=np.int32)
    assert bxvec.calib_expected(inp).tolist() == [12, 16, 12]

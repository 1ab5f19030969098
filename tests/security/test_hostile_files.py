"""After-the-run tools on hostile recordings: one clear line and a fitting exit status, never a traceback.

Each file is a short engine run written as the recorder writes it (tests/supcov/app/test_report.py's
``make_recording``), then damaged the way a crafted or corrupted file would be.  The tools run in
this process through the CLI's ``main`` (a traceback would be an exception escaping it).
"""

from __future__ import annotations

import sys
import struct
from pathlib import Path

import pytest

from supcov.mcap_io import McapRecorder, read_metadata, read_records
from supcov.wire import SCHEMA_VERSION

REPO = Path(__file__).resolve().parents[2]
TINY = str(REPO / "tests" / "data" / "tiny.toml")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_helpers import report_tests, run_cli  # noqa: E402  (one in-process CLI call for the hostile-file tests)


_rep = report_tests()


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("hostile") / "good.mcap"
    _rep.make_recording(path, TINY, 20)
    return path


def summary_start(data: bytes) -> int:
    """Offset of the summary section, from the footer (opcode, length, summary_start, summary_offset_start, crc, magic)."""
    return struct.unpack_from("<Q", data, len(data) - 8 - 4 - 8 - 8)[0]


def first_channel_in_summary(data: bytes) -> int:
    """Offset of the first Channel record (opcode 0x04) of the summary section."""
    at = summary_start(data)
    assert data[at] == 0x04, "the summary section no longer starts with the channels"
    return at


@pytest.mark.timeout(60)
def test_info_on_a_corrupt_summary_section_counts_by_scanning_and_says_why(good, tmp_path):
    """The mcap library checks no CRC in the summary: bad UTF-8 in a channel's topic, or statistics naming a
    channel id that is not there, escaped `supcov info` as a traceback (UnicodeDecodeError, KeyError)."""
    data = good.read_bytes()
    want = sum(1 for _ in read_records(good))
    ch = first_channel_in_summary(data)
    topic = ch + 1 + 8 + 2 + 2          # after opcode, record length, channel id and schema id
    topic_len = struct.unpack_from("<I", data, topic)[0]
    bad_utf8 = bytearray(data)
    bad_utf8[topic + 4] = 0xFF                               # the topic's first byte: not UTF-8
    bad_id = bytearray(data)
    struct.pack_into("<H", bad_id, ch + 1 + 8, 0x7777)       # the channel's id: statistics now name a missing one
    assert 0 < topic_len < 200 and data[topic + 4:topic + 4 + topic_len].startswith(b"supcov/")
    for name, blob, why in (("utf8", bad_utf8, "UnicodeDecodeError"), ("id", bad_id, "KeyError")):
        f = tmp_path / f"{name}.mcap"
        f.write_bytes(bytes(blob))
        rc, out, err = run_cli("info", str(f))
        assert rc == 0 and err == "", err
        status = next(line for line in out.splitlines() if line.startswith("Status:"))
        assert "summary section is corrupt" in status and why in status, status
        assert f"Messages:          {want}" in out      # every message found by the scan of the chunks
        rc, out, err = run_cli("info", "--json", str(f))
        assert rc == 0 and '"corrupt_summary"' in out


@pytest.mark.timeout(60)
def test_a_recording_whose_scenario_declares_a_huge_grid_is_one_line(good, tmp_path):
    """A crafted recording's scenario metadata with 1.6e13 grid cells: report and export built the grid and died
    of a MemoryError traceback (or, a little smaller, would have eaten the machine's memory).  (replay only
    re-publishes the recorded bytes and needs no grid.)"""
    meta = read_metadata(good)
    toml = meta["scenario"]["toml"].replace("bounds = [0.0, 0.0, 16.0, 16.0]", "bounds = [0.0, 0.0, 1e6, 1e6]")
    assert toml != meta["scenario"]["toml"]
    meta["scenario"]["toml"] = toml
    f = tmp_path / "huge.mcap"
    with McapRecorder(f, meta, fsync=False, overwrite=True) as rec:
        for n, r in enumerate(read_records(good)):
            rec.write(r.key, r.payload, r.log_time_ns)
    for args in (("report", str(f), "--no-figures", "--no-animation", "--quiet", "--out", str(tmp_path / "rep")),
                 ("export", str(f), "-o", str(tmp_path / "exp.mcap"))):
        rc, out, err = run_cli(*args)
        assert rc == 2, (args[0], rc, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "grid cells" in lines[0] and "4,194,304" in lines[0], (args[0], err)
    rc, out, err = run_cli("info", str(f))   # info describes the file, and says what is wrong with its scenario
    assert rc == 0 and "metadata TOML does not parse" in out and "grid cells" in out


def test_a_recording_with_wildcard_keys_gets_none_of_them_out_of_a_replay(tmp_path):
    """Before: `supcov replay` published every recorded key as it was, wildcards included, and a put on
    ``supcov/**`` reaches every subscriber of every run on the router (measured with a second run's clock
    subscriber).  A crafted recording could so inject into every run sharing a router; now such keys are
    never sent, and the final line counts them."""
    from supcov.app.replay import ReplayOptions, ReplayResult, Source, describe, is_literal_key, select

    path = tmp_path / "hostile.mcap"
    meta = {"supcov": {"run_id": "r1", "root": "supcov", "wire_schema": str(SCHEMA_VERSION)}}  # a crafter names the schema
    hostile = ["supcov/**", "supcov/*/clock", "supcov/r1/$*", "**", "supcov//clock", "supcov/r1/clock#", "/supcov"]
    with McapRecorder(path, meta, fsync=False) as rec:
        rec.write("supcov/r1/clock", b"genuine", 1)
        for n, key in enumerate(hostile):
            rec.write(key, b"hostile", 2 + n)
    assert is_literal_key("supcov/r1/agent/t0/1/pose") and not any(is_literal_key(k) for k in hostile)
    for opts in (ReplayOptions(), ReplayOptions(run_id="r2")):
        res = ReplayResult()
        sent = [(s.key, s.record.payload) for s in select(Source.open(path), opts, res.last)]
        assert sent == [("supcov/r1/clock" if opts.run_id is None else "supcov/r2/clock", b"genuine")]
        assert res.last.not_literal == len(hostile)
        assert f"{len(hostile)} on recorded keys with wildcards, not sent" in describe(res, opts)

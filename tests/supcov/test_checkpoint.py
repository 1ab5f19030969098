"""The state directory: atomic checkpoints, a journal that survives a torn write, and no foreign state."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from supcov.checkpoint import CheckpointError, Identity, StateDir


def ident(**kw) -> Identity:
    base = dict(run_id="r1", role="supervisor", name="t0", scenario_sha="abc", seed=0, strategy="supervised",
                mode="lockstep")
    return Identity(**{**base, **kw})


def test_checkpoint_round_trip_and_private_directory(tmp_path):
    d = StateDir(tmp_path / "state", ident())
    assert d.load() is None
    a = np.arange(12.0).reshape(3, 4)
    d.save({"a": a, "k": 7})
    st = StateDir(tmp_path / "state", ident()).load()
    assert st["k"] == 7 and st["a"].tobytes() == a.tobytes()
    assert stat.S_IMODE(os.stat(tmp_path / "state").st_mode) == 0o700
    assert stat.S_IMODE(os.stat(d.slots[1]).st_mode) == 0o600


@pytest.mark.parametrize("field,value", [("run_id", "r2"), ("scenario_sha", "other"), ("seed", 1),
                                         ("strategy", "switching"), ("mode", "realtime")])
def test_a_checkpoint_of_another_run_is_refused_naming_the_difference(tmp_path, field, value):
    StateDir(tmp_path, ident()).save({"k": 1})
    with pytest.raises(CheckpointError, match=field):
        StateDir(tmp_path, ident(**{field: value})).load()


def test_a_checkpoint_of_another_wire_schema_is_refused_in_one_error_naming_it(tmp_path):
    """A state directory left by an older supcov (a checkpoint holds that version's messages) is one clear
    error, not a KeyError from deep in a restore; so is one from before the schema was kept."""
    StateDir(tmp_path / "a", ident(wire_schema=2)).save({"k": 1})
    with pytest.raises(CheckpointError, match="wire schema 2, this one is 3"):
        StateDir(tmp_path / "a", ident(wire_schema=3)).load()
    StateDir(tmp_path / "b", ident()).save({"k": 1})   # written without the field
    with pytest.raises(CheckpointError, match="wire schema before 3"):
        StateDir(tmp_path / "b", ident(wire_schema=3)).load()


def test_a_torn_newest_checkpoint_falls_back_to_the_previous_one(tmp_path):
    d = StateDir(tmp_path, ident())
    d.save({"k": 1})
    d.save({"k": 2})
    d.save({"k": 3})     # slot 1 (k=3); slot 0 holds k=2
    d.close()
    # Killed in the middle of writing k=3: its slot's body no longer matches its CRC.
    raw = bytearray(d.slots[1].read_bytes())
    raw[-5] ^= 0xFF
    d.slots[1].write_bytes(bytes(raw))
    again = StateDir(tmp_path, ident())
    assert again.load()["k"] == 2
    again.save({"k": 4})  # into the torn slot, never over the intact k=2
    assert StateDir(tmp_path, ident()).load()["k"] == 4
    assert StateDir(tmp_path, ident())._read_slot(d.slots[0])[0] == 2
    again.close()


def test_no_intact_checkpoint_is_one_clear_error(tmp_path):
    d = StateDir(tmp_path, ident())
    for p in d.slots:
        p.write_bytes(b"\x80\x05garbage")
    with pytest.raises(CheckpointError, match="no intact checkpoint"):
        d.load()


def test_journal_goes_with_its_checkpoint_and_a_torn_record_ends_it(tmp_path):
    d = StateDir(tmp_path, ident())
    d.save_with_journal({"k": 0})
    for i in range(5):
        d.append(("in", f"key{i}", bytes([i]) * 10))
    gen = d.gen
    # A process killed in the middle of a write leaves a partial record at the end.
    with open(d.journal_path(gen), "ab") as fh:
        fh.write(b"\x00\x00\x01\x00partial")
    d.journal_close()
    st = StateDir(tmp_path, ident()).load()
    assert st["journal_gen"] == gen
    recs = list(d.records(gen))
    assert [r[1] for r in recs] == [f"key{i}" for i in range(5)]
    # The next checkpoint starts an empty journal and removes the old one only after it is in place.
    d.save_with_journal({"k": 1})
    assert d.gen == gen + 1 and list(d.records(d.gen)) == []
    assert not d.journal_path(gen).exists()
    assert StateDir(tmp_path, ident()).load()["journal_gen"] == d.gen
    d.journal_close()

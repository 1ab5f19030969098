"""A secure run's recording is signed by its recorder; ``supcov info`` and ``report`` verify it and say so.

Before, recordings were unsigned: whoever could write the file could rewrite it into a consistent one
(any MCAP writer recomputes the chunk CRCs) and every verdict was then the rewritten run's.  Here the
run folder is laid out as ``supcov run --secure`` leaves it (``certs/`` with the run's CA and
certificates, ``run.mcap`` and ``run.mcap.sig``); the live signing by the recorder, and the deletion of
the run's private keys, are checked in tests/security/test_secure_run.py.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import pytest

from supcov.mcap_io import McapRecorder, read_metadata, read_records
from supcov.scenario import load_scenario
from supcov.security.certs import identity, paths, run_identities, write_certs
from supcov.security.signing import signature_path, sign_recording, verify_recording

REPO = Path(__file__).resolve().parents[2]
TINY = str(REPO / "tests" / "data" / "tiny.toml")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_helpers import report_tests, run_cli  # noqa: E402  (one in-process CLI call for the hostile-file tests)


@pytest.fixture(scope="module")
def signed(tmp_path_factory) -> Path:
    """A run folder as a secure run leaves it, its recording signed by the run's recorder."""
    d = tmp_path_factory.mktemp("signed")
    write_certs(d / "certs", run_identities(load_scenario(TINY)))
    report_tests().make_recording(d / "run.mcap", TINY, 20)
    rec = paths(d / "certs", identity("recorder"))
    sign_recording(d / "run.mcap", rec.cert, rec.key)
    return d


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def rewrite(path: Path) -> None:
    """Rewrite a recording into a consistent MCAP file with one payload changed, as a tamperer would."""
    meta = read_metadata(path)
    records = list(read_records(path))
    at = next(i for i, r in enumerate(records) if r.key.endswith("/status"))
    tmp = path.with_name("rewritten.mcap")
    with McapRecorder(tmp, meta, fsync=False, overwrite=True) as rec:
        for n, r in enumerate(records):
            payload = r.payload if n != at else r.payload[:-1] + bytes([r.payload[-1] ^ 1])
            rec.write(r.key, payload, r.log_time_ns)
    tmp.replace(path)


@pytest.mark.timeout(60)
def test_a_signed_recording_verifies_and_info_and_report_say_so(signed, tmp_path):
    v = verify_recording(signed / "run.mcap")
    assert v.status == "valid" and v.signer == "recorder" and not v.bad
    rc, out, err = run_cli("info", str(signed / "run.mcap"))
    assert rc == 0 and "Signature:         valid: signed by the run's recorder" in out, out
    rc, out, err = run_cli("info", str(signed / "run.mcap"), "--json")
    assert rc == 0 and json.loads(out)["signature"]["status"] == "valid"
    rc, out, err = run_cli("report", str(signed / "run.mcap"), "--out", str(tmp_path / "rep"), "--no-figures",
                           "--no-animation", "--quiet")
    assert rc == 0 and "signature                      valid" in out, (rc, err)


@pytest.mark.timeout(60)
def test_a_rewritten_recording_is_tampered_and_exits_1(signed, tmp_path):
    d = copy_run(signed, tmp_path / "run")
    rewrite(d / "run.mcap")
    rc, out, err = run_cli("info", str(d / "run.mcap"))   # before: a consistent file, nothing to see
    assert rc == 1 and "NOT AUTHENTIC: the file changed after recorder signed it" in err, (rc, err)
    assert "Signature:         tampered" in out
    rc, out, err = run_cli("report", str(d / "run.mcap"), "--out", str(tmp_path / "rep"), "--no-figures",
                           "--no-animation", "--quiet")
    assert rc == 1 and "NOT AUTHENTIC" in err and "Traceback" not in err


@pytest.mark.timeout(60)
def test_a_signature_by_another_identity_or_another_ca_is_untrusted(signed, tmp_path):
    # Re-signed with a teammate's key of the same run (an agent's certificate is no recorder's) ...
    d = copy_run(signed, tmp_path / "agent")
    rewrite(d / "run.mcap")
    agent = paths(d / "certs", identity("agent", "t0", 0))
    sign_recording(d / "run.mcap", agent.cert, agent.key)
    v = verify_recording(d / "run.mcap")
    assert v.status == "untrusted" and v.signer == "agent-t0-0" and "not by the run's recorder" in v.message
    # ... or with a recorder certificate of another CA: untrusted against the run's CA, valid against its own.
    other = tmp_path / "other-certs"
    write_certs(other, ["recorder"])
    d = copy_run(signed, tmp_path / "other")
    rewrite(d / "run.mcap")
    sign_recording(d / "run.mcap", other / "recorder.pem", other / "recorder.key")
    v = verify_recording(d / "run.mcap")
    assert v.status == "untrusted" and "did not issue" in v.message
    rc, out, err = run_cli("info", str(d / "run.mcap"))
    assert rc == 1 and "NOT AUTHENTIC" in err
    assert verify_recording(d / "run.mcap", ca=other / "ca.pem").status == "valid"
    # --ca pins the trusted CA: the run folder's own ca.pem replaced by the tamperer's does not help him.
    shutil.copy(other / "ca.pem", d / "certs" / "ca.pem")
    assert verify_recording(d / "run.mcap").status == "valid"
    assert verify_recording(d / "run.mcap", ca=signed / "certs" / "ca.pem").status == "untrusted"
    rc, out, err = run_cli("info", str(d / "run.mcap"), "--ca", str(signed / "certs" / "ca.pem"))
    assert rc == 1 and "NOT AUTHENTIC" in err


@pytest.mark.timeout(60)
def test_missing_malformed_and_unsigned_are_told_apart(signed, tmp_path):
    d = copy_run(signed, tmp_path / "run")
    sig = signature_path(d / "run.mcap")
    good_sig = sig.read_text()
    for garbage in (b"\xff\x00not json", json.dumps({"format": "x"}).encode(), b"{" * 100_000, b"[" * 60_000,
                    good_sig.replace('"signature": "', '"signature": "!!').encode()):
        sig.write_bytes(garbage)
        v = verify_recording(d / "run.mcap")
        assert v.status == "malformed", (garbage[:20], v)
        rc, out, err = run_cli("info", str(d / "run.mcap"))
        assert rc == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    sig.unlink()
    os.mkfifo(sig)   # reading it would block for ever
    assert verify_recording(d / "run.mcap").status == "malformed"
    sig.unlink()
    # A signature that is the recorder's, over another digest: tampered (the signature does not verify).
    doc = json.loads(good_sig)
    doc["sha256"] = "0" * 64
    sig.write_text(json.dumps(doc))
    assert verify_recording(d / "run.mcap").status == "tampered"
    sig.unlink()
    v = verify_recording(d / "run.mcap")
    assert v.status == "missing" and not v.bad   # a killed recorder's file has none: said, not failed
    shutil.rmtree(d / "certs")
    assert verify_recording(d / "run.mcap").status == "unsigned"
    rc, out, err = run_cli("info", str(d / "run.mcap"), "--ca", str(tmp_path / "nope.pem"))
    assert rc != 0 and "nope.pem" in err and len(err.strip().splitlines()) == 1


@pytest.mark.timeout(120)
@pytest.mark.parametrize("command", ["recover", "export"])
def test_recover_and_export_check_the_source_signature_and_say_their_output_is_unsigned(signed, tmp_path, command):
    """Before: both read a tampered recording without a word and wrote a new, clean-looking (unsigned) file of it."""
    rc, out, err = run_cli(command, str(signed / "run.mcap"), "-o", str(tmp_path / "good.mcap"))
    assert rc == 0, err
    assert "source signature: valid: signed by the run's recorder" in out, out
    assert f"{tmp_path / 'good.mcap'} is not signed" in out
    d = copy_run(signed, tmp_path / "run")
    rewrite(d / "run.mcap")
    rc, out, err = run_cli(command, str(d / "run.mcap"), "-o", str(tmp_path / "bad.mcap"))
    assert rc == 1 and "signature is tampered" in err and "refusing to write an unsigned copy" in err, (rc, err)
    assert not (tmp_path / "bad.mcap").exists()
    rc, out, err = run_cli(command, str(d / "run.mcap"), "-o", str(tmp_path / "bad.mcap"), "--ignore-signature")
    assert rc == 0 and "source signature: tampered" in out and (tmp_path / "bad.mcap").exists(), (rc, err)
    # Another CA than the folder's makes the genuine file untrusted: --ca is honoured.
    other = tmp_path / "other"
    write_certs(other, ["recorder"])
    rc, out, err = run_cli(command, str(signed / "run.mcap"), "-o", str(tmp_path / "o.mcap"), "--ca",
                           str(other / "ca.pem"))
    assert rc == 1 and "signature is untrusted" in err, (rc, err)


@pytest.mark.timeout(60)
def test_a_ca_that_is_a_fifo_or_huge_is_one_line_not_a_hang(signed, tmp_path):
    """Before: `--ca FIFO` blocked for ever; a sparse 3 GiB `ca.pem` (in the folder someone hands you, the
    default CA) was read whole: 3.2 GB of memory and 45 s before the error.  Now one line, exit 2, at once."""
    fifo = tmp_path / "ca.fifo"
    os.mkfifo(fifo)
    rc, out, err = run_cli("info", str(signed / "run.mcap"), "--ca", str(fifo))
    assert rc == 2 and "is not a regular file" in err, (rc, err)
    d = copy_run(signed, tmp_path / "run")
    with open(d / "certs" / "ca.pem", "r+b") as fh:
        fh.truncate(3 << 30)   # sparse: no disk used
    for command in (["info"], ["export", "-o", str(tmp_path / "x.mcap")]):
        rc, out, err = run_cli(command[0], str(d / "run.mcap"), *command[1:])
        assert rc == 2 and f"has {3 << 30} bytes, more than a PEM file's" in err, (command, rc, err)

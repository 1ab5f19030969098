"""Every command that takes a scenario, given a file that is not a UTF-8 text file: one line naming it, exit 2.

Before, the UTF-8 decoding error escaped from the file read and each command died with a traceback.
The commands run in this process through the CLI's ``main`` (a traceback would be an exception
escaping it); each fails while loading the scenario, before it opens a session or starts a process.
"""

from __future__ import annotations

import sys
import os
from pathlib import Path

import pytest


REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "tests" / "data" / "tiny.toml"

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_helpers import run_cli  # noqa: E402  (one in-process CLI call for the hostile-file tests)


def hostile_files(d: Path) -> dict[str, Path]:
    binary = d / "binary.toml"
    # Bytes that are no UTF-8 at all (0xff never occurs in it), among a scenario's text.
    binary.write_bytes(bytes(range(256)) * 4)
    latin1 = d / "latin1.toml"
    # A real scenario whose description is in Latin-1: valid TOML once decoded right, but not UTF-8.
    latin1.write_bytes(TINY.read_bytes().replace(b'description = "', 'description = "Zürich '.encode("latin-1"), 1))
    assert b"\xfc" in latin1.read_bytes()
    return {"binary": binary, "latin1": latin1}


COMMANDS = [
    ("sim", "{f}", "--out", "{d}/out"),
    ("run", "{f}", "--out", "{d}/out"),
    ("view", "{f}", "--port", "0"),
    ("certs", "{d}/certs", "{f}"),
    ("acl", "{f}"),
    ("world", "{f}"),
    ("supervisor", "{f}", "--team", "t0"),
    ("agent", "{f}", "--team", "t0", "--agent", "0"),
    ("record", "{f}", "-o", "{d}/x.mcap"),
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kind", ["binary", "latin1"])
def test_every_command_given_a_non_utf8_scenario_file_says_so_in_one_line(tmp_path, kind):
    path = hostile_files(tmp_path)[kind]
    for cmd in COMMANDS:
        args = [a.format(f=path, d=tmp_path) for a in cmd]
        rc, out, err = run_cli(*args)
        lines = err.strip().splitlines()
        assert rc == 2, (args, rc, err)
        assert len(lines) == 1 and str(path) in lines[0] and "UTF-8" in lines[0], (args, err)
        assert "Traceback" not in err + out
        assert not (tmp_path / "certs").exists() and not (tmp_path / "x.mcap").exists()


@pytest.mark.timeout(30)
def test_a_directory_named_as_a_scenario_is_not_a_file(tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    rc, _, err = run_cli("sim", str(d), "--out", str(tmp_path / "out"))
    assert rc == 2 and err.strip().splitlines() == [f"supcov: bad scenario: scenario file {d} is not a file"]


@pytest.mark.timeout(30)
def test_a_non_utf8_file_in_the_scenario_folders_is_listed_as_invalid_and_shown_as_one_line(tmp_path, monkeypatch):
    files = hostile_files(tmp_path)
    folder = tmp_path / "scenarios"
    folder.mkdir()
    os.replace(files["binary"], folder / "bad.toml")
    monkeypatch.setenv("SUPCOV_SCENARIOS", str(folder))
    rc, out, err = run_cli("scenarios")
    assert rc == 0, err
    listed = out.splitlines()
    at = listed.index(next(line for line in listed if line.startswith("bad ")))
    assert "INVALID" in listed[at] and "UTF-8" in listed[at]
    assert any(line.startswith("default ") and "INVALID" not in line for line in listed)
    rc, out, err = run_cli("scenarios", "show", "bad")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "UTF-8" in err and "Traceback" not in err
    rc, _, err = run_cli("sim", "bad", "--out", str(tmp_path / "out"))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "bad.toml" in err


@pytest.mark.timeout(60)
def test_a_certificate_directory_with_a_broken_or_wrong_file_is_one_line_naming_it(tmp_path):
    """Zenoh given a garbage CA, certificate or key only failed to connect: "no zenoh router answered", as if the
    router were down (after --startup-timeout).  Now the role names the file, before it tries to connect."""
    from supcov.security.certs import run_identities, write_certs
    from supcov.scenario import load_scenario

    certs = tmp_path / "certs"
    write_certs(certs, run_identities(load_scenario(str(TINY))))
    good = {p.name: p.read_bytes() for p in certs.iterdir()}
    role = ["world", str(TINY), "--certs", str(certs), "--connect", "tls/127.0.0.1:9", "--startup-timeout", "30"]
    cases = {
        "ca.pem": (b"\x00garbage", "ca.pem is not a PEM certificate"),
        "world.pem": (good["agent-t0-0.pem"], "world.pem is the certificate of 'agent-t0-0', not of 'world'"),
        "world.key": (bytes(range(200)), "world.key is not a PEM private key"),
    }
    for name, (data, want) in cases.items():
        (certs / name).write_bytes(data)
        rc, out, err = run_cli(*role)
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and want in lines[0], (name, rc, err)
        (certs / name).write_bytes(good[name])

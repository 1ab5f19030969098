"""`supcov run --secure` end to end, and attacked: mTLS-only router, least-privilege ACL per identity.

The attack test runs one secure lockstep run of a small two-team scenario while several
attackers (tests/security/attacker.py, separate processes) hit its router at once: without a
certificate, on plain TCP, with a certificate of another run's CA, with a teammate's
certificate and with other teams' certificates; each forges every kind of message on
every key it does not own, declares liveliness tokens in others' names, floods and replays
another run's recording.  The attacked run must equal both an unattacked secure run
(message by message, on every key) and the in-process engine, and no attacker may have
read anything it is not entitled to.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
from collections import defaultdict
from pathlib import Path

import pytest
import zenoh

from supcov import wire
from supcov.keys import Keys
from supcov.mcap_io import read_records
from supcov.scenario import load_scenario
from supcov.security.acl import plan, team_sizes
from supcov.security.certs import common_name, run_identities, write_certs
from supcov.security.signing import verify_recording
from supcov.zenoh_io import ZenohArgs, make_config

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_helpers import wait_for, wait_run_info  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "supcov" / "app"))
from test_launch import assert_bit_for_bit  # noqa: E402  (the one bit-for-bit check of a lockstep recording)

DATA = Path(__file__).resolve().parents[1] / "data"
TWO_TEAMS = str(DATA / "tiny-two-teams.toml")
ATTACKER = str(Path(__file__).with_name("attacker.py"))
CLI = [sys.executable, "-m", "supcov.app.cli"]
FORGED_SEQ = 10 ** 6


def read_line(proc: subprocess.Popen, timeout: float) -> str:
    """The next stdout line of ``proc`` within ``timeout`` s ('' if it exited first)."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        raise AssertionError(f"no output from {proc.args} within {timeout} s")
    line = proc.stdout.readline().strip()
    if not line:
        proc.wait(timeout=10)
        raise AssertionError(f"{proc.args} exited {proc.returncode}: {proc.stderr.read()[-2000:]}")
    return line


def lockstep_equals_engine(mcap: Path) -> None:
    assert_bit_for_bit(mcap)


def check_certs_dir(certs: Path, sc) -> None:
    """During the run: a certificate per identity, no private key (they stay in memory), no CA key."""
    for name in ["router", *run_identities(sc)]:
        assert common_name(certs / f"{name}.pem") == name
    assert sorted(p.name for p in certs.glob("*.key")) == [], "no private key may be in the run folder"


def stolen_certs(info: dict, dest: Path, identities: list[str]) -> str:
    """A certificate directory with the keys of ``identities``, read out of their live processes.

    The run folder holds no key (supcov.security.keyfds): each process reads its own from an inherited
    descriptor, which a process of the same user can still open through /proc/<pid>/fd — the way an
    attacker on the account gets a certificate holder's key, and this test its "compromised" identities.
    """
    certs = Path(info["certs"])
    dest.mkdir()
    shutil.copy(certs / "ca.pem", dest / "ca.pem")
    for ident in identities:
        role, _, rest = ident.partition("-")
        child = "/".join([role, *rest.split("-")]) if rest else role
        pid = info["children"][child]
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        fd = argv[argv.index(b"--key") + 1].decode().rsplit("/", 1)[1]
        shutil.copy(certs / f"{ident}.pem", dest / f"{ident}.pem")
        key = dest / f"{ident}.key"
        key.write_bytes(Path(f"/proc/{pid}/fd/{fd}").read_bytes())
        key.chmod(0o600)
    return str(dest)


def check_finished_secure_run(run_dir: Path, sc, stdout: str) -> None:
    """After the run: every private key deleted (the certificates kept), and the recording signed by the recorder."""
    certs = run_dir / "certs"
    assert sorted(p.name for p in certs.glob("*.key")) == []
    assert all(common_name(certs / f"{name}.pem") == name for name in ["router", *run_identities(sc)])
    v = verify_recording(run_dir / "run.mcap")
    assert v.status == "valid" and v.signer == "recorder", v
    assert "recording signature            valid: signed by the run's recorder" in stdout


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_secure_lockstep_run_of_a_shipped_scenario_reproduces_the_engine(tmp_path):
    out = tmp_path / "run"
    res = subprocess.run([*CLI, "run", "default", "--secure", "--out", str(out), "--quiet", "--no-figures"],
                         capture_output=True, text=True, timeout=880)
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads((out / "run.json").read_text())
    assert info["secure"] is True and info["router"].startswith("tls/127.0.0.1:")
    check_finished_secure_run(out, load_scenario("default"), res.stdout)
    lockstep_equals_engine(out / "run.mcap")
    s = json.loads((out / "summary.json").read_text())
    assert s["goal_reached"] and s["invalid_messages"] == 0 and s["lost_agents"] == []


def records_by_key(mcap: Path, prefix: str) -> dict[str, list]:
    out: dict[str, list] = defaultdict(list)
    for r in read_records(mcap):
        assert r.key.startswith(prefix + "/"), r.key
        out[r.key[len(prefix) + 1:]].append(r.payload)
    return out


def without_repeats(payloads: list) -> list:
    """The payloads with each immediate exact repeat (a republished output) left out."""
    return [p for i, p in enumerate(payloads) if i == 0 or p != payloads[i - 1]]


class LivelinessWatch:
    """Every liveliness key seen on a run (as one identity entitled to watch sees them)."""

    def __init__(self, endpoint: str, certs: str, identity: str, pattern: str):
        self.lock = threading.Lock()
        self.seen: set[str] = set()
        self.present: set[str] = set()
        self.s = zenoh.open(make_config(ZenohArgs(mode="client", connect=[endpoint], certs=certs,
                                                  identity=identity)))
        self.sub = self.s.liveliness().declare_subscriber(pattern, self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self.lock:
            self.seen.add(key)
            (self.present.add if sample.kind == zenoh.SampleKind.PUT else self.present.discard)(key)

    def close(self) -> None:
        self.sub.undeclare()
        self.s.close()


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_attacks_on_a_secure_lockstep_run_change_nothing(tmp_path):
    sc = load_scenario(TWO_TEAMS)
    # An unattacked secure run: the reference for every message, and the recording to replay.
    base = tmp_path / "base"
    res = subprocess.run([*CLI, "run", TWO_TEAMS, "--secure", "--out", str(base), "--quiet", "--no-figures"],
                         capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-3000:]
    check_finished_secure_run(base, sc, res.stdout)
    # Another CA's certificates, keys included (the finished run's keys are deleted).
    other_ca = tmp_path / "other-ca"
    write_certs(other_ca, run_identities(sc))

    run_dir = tmp_path / "attacked"
    run = subprocess.Popen([*CLI, "run", TWO_TEAMS, "--secure", "--out", str(run_dir), "--quiet", "--no-figures"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    attackers: dict[str, tuple[subprocess.Popen, Path]] = {}
    watch = None
    try:
        info = wait_run_info(run_dir)
        ep, run_id = info["router"], info["run_id"]
        keys = Keys(run=run_id)
        port = ep.rsplit(":", 1)[1]
        check_certs_dir(Path(info["certs"]), sc)
        # At once, as before with the run folder's keys: the children hold theirs from their first instruction.
        certs = stolen_certs(info, tmp_path / "stolen",
                             ["recorder", "agent-t0-1", "agent-t1-0", "supervisor-t1"])
        watch = LivelinessWatch(ep, certs, "recorder", keys.alive("") + "**")
        common = ["--scenario", TWO_TEAMS, "--run-id", run_id]
        cases = {
            "no-certificate": ["--router", ep, "--ca-only", certs],
            "plain-tcp": ["--router", f"tcp/127.0.0.1:{port}"],
            "other-ca": ["--router", ep, "--certs", str(other_ca), "--identity", "agent-t0-0"],
            "teammate": ["--router", ep, "--certs", certs, "--identity", "agent-t0-1",
                         "--replay", str(base / "run.mcap")],
            "other-team-agent": ["--router", ep, "--certs", certs, "--identity", "agent-t1-0",
                                 "--replay", str(base / "run.mcap")],
            "other-team-supervisor": ["--router", ep, "--certs", certs, "--identity", "supervisor-t1"],
        }
        for label, args in cases.items():
            report = tmp_path / f"attack-{label}.json"
            p = subprocess.Popen([sys.executable, ATTACKER, *common, *args, "--report", str(report)],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            attackers[label] = (p, report)
        first = {label: read_line(p, 120) for label, (p, _) in attackers.items()}
        assert first == {"no-certificate": "refused", "plain-tcp": "refused", "other-ca": "refused",
                         "teammate": "ready", "other-team-agent": "ready", "other-team-supervisor": "ready"}, first

        out, err = run.communicate(timeout=600)
        assert run.returncode == 0, err[-3000:]
        # Every process of the run has left; the attackers are still connected, holding their
        # tokens: had any got through, the watcher would still see it present.
        legit = {keys.alive("world"), keys.alive("recorder")} | {keys.alive("supervisor", t.name) for t in sc.teams} \
            | {keys.alive("agent", t, i) for t, i in sc.agent_ids()}
        wait_for(lambda: not watch.present, 30, "every token gone after the run")
        assert watch.seen <= legit, watch.seen - legit
        assert all(p.poll() is None for label, (p, _) in attackers.items() if first[label] == "ready")
    finally:
        for p, _ in attackers.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p, _ in attackers.values():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if watch is not None:
            watch.close()
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
            run.wait(timeout=60)

    reports = {label: json.loads(r.read_text()) for label, (_, r) in attackers.items()}
    for label in ("no-certificate", "plain-tcp", "other-ca"):
        assert reports[label]["connected"] is False, (label, reports[label])
    rights = plan(team_sizes(sc), keys)
    for label in ("teammate", "other-team-agent", "other-team-supervisor"):
        r = reports[label]
        assert r["connected"] and r["rounds"] >= 3 and r["puts"] > 1000, (label, r)
        # It was on the live bus during the run (it read the clock it may read) ...
        assert r["received_allowed"] > 0 and r["max_clock_k"] > 100, (label, r)
        # ... and received nothing it may not read.
        assert r["received_forbidden"] == {}, (label, r["received_forbidden"])
        if rights[r["identity"]].watches is None:
            assert r["liveliness_seen"] == [], (label, r["liveliness_seen"])
    assert reports["teammate"]["replayed"] > 1000 and reports["other-team-agent"]["replayed"] > 1000

    # Nothing forged reached the recording: message for message it is the unattacked run's.
    attacked = records_by_key(run_dir / "run.mcap", keys.prefix)
    base_info = json.loads((base / "run.json").read_text())
    reference = records_by_key(base / "run.mcap", Keys(run=base_info["run_id"]).prefix)
    assert set(attacked) == set(reference)
    ctx = wire.WireContext.from_scenario(sc)
    for key, payloads in attacked.items():
        if key.startswith("stats/"):
            # Periodic health reports follow wall time; they must still all be the node's own: one unbroken
            # run of its sequence numbers. The first may be missing: a node reports from its own start,
            # and under load a report or two can precede the recorder's subscription.
            seqs = [wire.decode("stats", p, ctx)[1] for p in without_repeats(payloads)]
            assert seqs and seqs == list(range(seqs[0], seqs[0] + len(seqs))), key
            # At most one final report (the attackers forge finals; a slow process's own may come
            # after the recorder's drain timeout, and the recorder's own after its file is closed).
            assert sum(wire.decode("stats", p, ctx)[0].final for p in payloads) <= 1, key
        else:
            # A node that saw no progress for a second puts its newest output again (byte for byte; the
            # receivers drop it), which a loaded machine does in either run: compare without such repeats.
            got, want = without_repeats(payloads), without_repeats(reference[key])
            assert got == want, f"{key}: {len(got)} vs {len(want)} messages"
    # Nor any process: nobody counted an invalid or implausible message, and the run equals `supcov sim`.
    # (Every forgery the router let through would also be in the recording, which reads every key.
    # `dropped_messages` is not asserted: under load the nodes' own re-sends after a starved moment
    # arrive as stale repeats and are dropped by design — seen once with 1 dropped in a loaded suite.)
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["goal_reached"] and s["invalid_messages"] == 0 and s["implausible_messages"] == 0
    assert s["lost_agents"] == [] and s["failed"] == []
    check_finished_secure_run(run_dir, sc, out)
    lockstep_equals_engine(run_dir / "run.mcap")


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_same_attacker_gets_through_to_an_insecure_run(tmp_path):
    """Control: the attacker harness is a real attack; without --secure its forgeries land."""
    run_dir = tmp_path / "plain"
    run = subprocess.Popen([*CLI, "run", TWO_TEAMS, "--out", str(run_dir), "--quiet", "--no-figures"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    report = tmp_path / "attack.json"
    att = None
    try:
        info = wait_run_info(run_dir)
        att = subprocess.Popen([sys.executable, ATTACKER, "--scenario", TWO_TEAMS, "--run-id", info["run_id"],
                                "--router", info["router"], "--report", str(report)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert read_line(att, 120) == "ready"
        out, err = run.communicate(timeout=500)
    finally:
        if att is not None and att.poll() is None:
            att.send_signal(signal.SIGTERM)
            att.wait(timeout=30)
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
            run.wait(timeout=60)
    r = json.loads(report.read_text())
    assert r["connected"] and r["received_forbidden"], "an outsider reads everything on a plain bus"
    keys = Keys(run=info["run_id"])
    assert (run_dir / "run.mcap").exists(), f"the plain run left no recording (exit {run.returncode}): {err[-3000:]}"
    forged = [rec.key for rec in read_records(run_dir / "run.mcap")
              if rec.key.startswith(keys.prefix) and _seq(rec.payload) >= FORGED_SEQ]
    assert forged, "no forged message reached the recorder of an insecure run"


def _seq(payload: bytes) -> int:
    import msgpack

    try:
        return int(msgpack.unpackb(payload).get("seq", -1))
    except Exception:  # noqa: BLE001 - garbage has no sequence number
        return -1

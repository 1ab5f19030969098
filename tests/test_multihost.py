"""A multi-host run as hosts: Linux network namespaces on a private bridge, every host started by
deploy/launch-hosts.sh itself.

Layout: a base host (router, world, recorder, supervisor) and two robot hosts (agents 0–1 and agent
2 of tests/data/tiny.toml, shortened), each a network namespace with one veth link to a Linux bridge
in one more namespace.  Addresses (10.213.0.0/24) exist only inside those namespaces; nothing is
sent anywhere else.  The namespaces carry this process's id, and every namespace (with every link
in it) and every process in them is removed on every path, failures included.  Where namespaces
cannot be made (not root, no `ip`, no permission in a container) the tests are skipped, saying why.

A secure variant (mutual TLS) needs nothing but other arguments to :func:`launch_hosts`: the
router endpoint (``tls/10.213.0.1:7448``), the router's and the clients' config files (the
``router_config``/``client_config`` parameters, i.e. ``SUPCOV_ROUTER_CONFIG``/``SUPCOV_CLIENT_CONFIG``)
or extra options (``router_opts`` for ``supcov router``, ``node_opts`` for the other roles).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from supcov.analysis.recording import load_recording
from supcov.app.launch import write_run_outputs
from supcov.node import NODE_LEASE_MS

sys.path.insert(0, str(Path(__file__).resolve().parent / "supcov" / "app"))
from test_launch import assert_bit_for_bit  # noqa: E402  (the one bit-for-bit check of a lockstep recording)

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "deploy" / "launch-hosts.sh"
TINY = ROOT / "tests" / "data" / "tiny.toml"
SUBNET = "10.213.0"  # /24, only inside the namespaces made here
BASE_ADDR = f"{SUBNET}.1"
ROUTER = f"tcp/{BASE_ADDR}:7447"
HOSTS = ("base", "robot1", "robot2")


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


@dataclass
class Net:
    """The namespaces of one test module: ``ns[host]`` for each host, ``bridge`` for the switch."""

    bridge: str
    ns: dict[str, str]
    addr: dict[str, str]
    made: list[str] = field(default_factory=list)

    def link(self, host: str, up: bool, *, side: str = "host") -> None:
        """Take the host's only network link down (or up again): ``side="host"`` inside its namespace
        (its interface goes down: its sockets see errors at once), ``"switch"`` at the bridge's port
        (packets are lost silently, as with a cable unplugged further away)."""
        if side == "host":
            _ip("-n", self.ns[host], "link", "set", "eth0", "up" if up else "down")
        else:
            _ip("-n", self.bridge, "link", "set", f"port{HOSTS.index(host)}", "up" if up else "down")

    def kill_everything(self) -> None:
        """SIGKILL whatever still runs inside the namespaces (only processes this module started)."""
        for name in self.made:
            res = _ip("netns", "pids", name, check=False)
            for pid in res.stdout.split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass

    def remove(self) -> None:
        self.kill_everything()
        for name in reversed(self.made):  # deleting a namespace deletes the links inside it
            _ip("netns", "del", name, check=False)
        self.made.clear()


def _skip_reason() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "making network namespaces needs root (CI runs as root)"
    if shutil.which("ip") is None:
        return "no `ip` command (install iproute2)"
    return None


@pytest.fixture(scope="module")
def net():
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    tag = f"supcov{os.getpid()}"
    n = Net(bridge=f"{tag}-sw", ns={h: f"{tag}-{h}" for h in HOSTS},
            addr={h: f"{SUBNET}.{i + 1}" for i, h in enumerate(HOSTS)})
    try:
        for name in (n.bridge, *n.ns.values()):
            res = _ip("netns", "add", name, check=False)
            if res.returncode != 0:
                pytest.skip(f"cannot make a network namespace here: {res.stderr.strip()}")
            n.made.append(name)
        _ip("-n", n.bridge, "link", "add", "br0", "type", "bridge")  # STP off: forwards at once
        _ip("-n", n.bridge, "link", "set", "br0", "up")
        for i, host in enumerate(HOSTS):
            ns, port = n.ns[host], f"port{i}"
            # Made inside the host's namespace with its peer inside the bridge's: never in this one.
            _ip("-n", ns, "link", "add", "eth0", "type", "veth", "peer", "name", port, "netns", n.bridge)
            _ip("-n", ns, "addr", "add", f"{n.addr[host]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", n.bridge, "link", "set", port, "master", "br0", "up")
        yield n
    finally:
        n.remove()


@dataclass
class Host:
    name: str
    proc: subprocess.Popen
    log: Path

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


def launch_hosts(net: Net, tmp: Path, layout: dict[str, list[str]], scenario: Path, run_id: str, *,
                 router: str = ROUTER, node_opts: tuple[str, ...] = (), router_opts: tuple[str, ...] = (),
                 router_config: Path | None = None, client_config: Path | None = None) -> dict[str, Host]:
    """Start ``deploy/launch-hosts.sh ROLES -- scenario run_id router node_opts`` in each host's namespace,
    in the order of ``layout`` (the robots first shows the start order does not matter)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", SUPCOV=f"{sys.executable} -m supcov.app.cli")
    if router_opts:
        env["SUPCOV_ROUTER_OPTS"] = " ".join(router_opts)
    if router_config:
        env["SUPCOV_ROUTER_CONFIG"] = str(router_config)
    if client_config:
        env["SUPCOV_CLIENT_CONFIG"] = str(client_config)
    hosts = {}
    for host, roles in layout.items():
        log = tmp / f"{host}.log"
        with open(log, "wb") as fh:
            proc = subprocess.Popen(["ip", "netns", "exec", net.ns[host], "bash", str(SCRIPT), *roles, "--",
                                     str(scenario), run_id, router, *node_opts],
                                    stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                    cwd=tmp)
        hosts[host] = Host(host, proc, log)
    return hosts


def wait_hosts(hosts: dict[str, Host], timeout: float) -> dict[str, int]:
    """Every host's exit status; fails (naming who) if one is still running after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    codes = {}
    for name, h in hosts.items():
        try:
            codes[name] = h.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    hung = [n for n in hosts if n not in codes]
    if hung:
        for h in hosts.values():
            if h.proc.poll() is None:
                h.proc.send_signal(signal.SIGTERM)  # the script stops its roles
        for h in hosts.values():
            try:
                h.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                h.proc.kill()
        logs = "\n".join(f"--- {h.name}\n{h.text()[-3000:]}" for h in hosts.values())
        raise AssertionError(f"hosts still running after {timeout:g} s: {', '.join(hung)}\n{logs}")
    return codes


def wait_for_line(host: Host, text: str, timeout: float) -> float:
    """Bounded wait until ``text`` shows in the host's log; returns when (monotonic)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in host.text():
            return time.monotonic()
        if host.proc.poll() is not None:
            raise AssertionError(f"{host.name} exited ({host.proc.returncode}) before {text!r}:\n{host.text()}")
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} from {host.name} within {timeout} s:\n{host.text()[-3000:]}")


def short_tiny(tmp: Path, t_max: float) -> Path:
    """tests/data/tiny.toml ending at ``t_max`` simulated seconds (every host reads this same file)."""
    text = TINY.read_text()
    assert "t_max = 600.0" in text
    path = tmp / "scenario.toml"
    path.write_text(text.replace("t_max = 600.0", f"t_max = {t_max}"))
    return path


def layout(mcap: str) -> dict[str, list[str]]:
    return {"robot2": ["agent:t0:2"], "robot1": ["agent:t0:0", "agent:t0:1"],
            "base": ["router", "world", f"record:{mcap}", "supervisor:t0"]}


def run_three_hosts_and_compare(net, tmp_path, run_id: str, **launch) -> float:
    """Start the three hosts on a short tiny run; check the recording equals the reference engine
    bit for bit; return the wall time."""
    scenario = short_tiny(tmp_path, 40.0)  # 800 ticks (the goal takes 3,000: 40 s more)
    t0 = time.monotonic()
    hosts = launch_hosts(net, tmp_path, layout("run.mcap"), scenario, run_id, **launch)
    codes = wait_hosts(hosts, 180)
    wall = time.monotonic() - t0
    logs = "\n".join(f"--- {h.name}\n{h.text()[-2000:]}" for h in hosts.values())
    assert codes == {"robot2": 0, "robot1": 0, "base": 0}, logs
    # The robots started first and waited for the router: they said so, in one line each.
    for h in ("robot1", "robot2"):
        assert "Traceback" not in hosts[h].text(), logs
    assert_bit_for_bit(tmp_path / "run.mcap")
    rec = load_recording(tmp_path / "run.mcap")
    health = rec.health()
    assert health["invalid_messages"] == 0 and rec.lost_agents() == []
    return wall


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_three_hosts_in_lockstep_equal_the_reference_engine(net, tmp_path):
    wall = run_three_hosts_and_compare(net, tmp_path, "hosts-lockstep")
    print(f"three hosts, lockstep: {wall:.1f} s wall")


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_three_secure_hosts_in_lockstep_equal_the_reference_engine(net, tmp_path):
    """The same layout with mutual TLS and the generated least-privilege ACL, as deploy/README.md says:
    `supcov certs` with the router's address, `supcov acl` for the run, `--certs DIR` on every role."""
    run_id, router = "hosts-secure", f"tls/{BASE_ADDR}:7448"
    certs, conf = tmp_path / "certs", tmp_path / "router-tls.json5"
    cli = [sys.executable, "-m", "supcov.app.cli"]
    subprocess.run([*cli, "certs", str(certs), str(TINY), "--router-host", BASE_ADDR], check=True, timeout=60,
                   capture_output=True)
    subprocess.run([*cli, "acl", str(TINY), "--run-id", run_id, "--certs-dir", str(certs), "--listen", router,
                    "--output", str(conf)], check=True, timeout=60, capture_output=True)
    wall = run_three_hosts_and_compare(net, tmp_path, run_id, router=router, router_config=conf,
                                       node_opts=("--certs", str(certs)))
    print(f"three hosts, lockstep, mutual TLS + ACL: {wall:.1f} s wall")


def log_times(mcap: Path) -> dict[str, list[float]]:
    """Wall-clock arrival time (s, the recorder's log time) of every message, per key."""
    from mcap.reader import make_reader

    times: dict[str, list[float]] = {}
    with open(mcap, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages():
            times.setdefault(ch.topic, []).append(msg.log_time / 1e9)
    return times


def longest_gap(ts: list[float]) -> float:
    return max((b - a for a, b in zip(ts, ts[1:])), default=0.0)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_robot_host_whose_link_goes_down_in_realtime_never_hangs_the_run(net, tmp_path):
    """Robot host 1 loses its link for a few seconds in a realtime run (SUPCOV_TEST_LINK_DOWN_S, default 4;
    SUPCOV_TEST_LINK_SIDE=switch cuts the bridge's port instead of the host's interface).

    Every host must end on its own within bounded time with status 0 and no traceback, the run must
    stay collision-free, the other robot host must not notice, and the cut host's agents must
    reconnect.  Its robots are either taken back into the run or declared lost, which stops them.
    """
    scenario = short_tiny(tmp_path, 30.0)
    down_s = float(os.environ.get("SUPCOV_TEST_LINK_DOWN_S", "4"))
    side = os.environ.get("SUPCOV_TEST_LINK_SIDE", "host")
    hosts = launch_hosts(net, tmp_path, layout("run.mcap"), scenario, "hosts-realtime",
                         node_opts=("--time-mode", "realtime", "--speed", "2", "--lost-timeout", "10"))
    wait_for_line(hosts["base"], "starting realtime run", 90)
    time.sleep(3.0)  # 6 s into the run (of 30 s simulated, 15 s wall) before the outage; not a synchronisation
    t_down = time.time()
    net.link("robot1", up=False, side=side)
    time.sleep(down_s)  # the outage itself
    net.link("robot1", up=True, side=side)
    t_up = time.time()
    codes = wait_hosts(hosts, 120)
    t_end = time.time()
    logs = "\n".join(f"--- {h.name}\n{h.text()[-4000:]}" for h in hosts.values())
    assert codes == {"robot2": 0, "robot1": 0, "base": 0}, logs  # robot1's agents heard the end: reconnected
    for h in hosts.values():
        assert "Traceback" not in h.text(), logs
    mcap = tmp_path / "run.mcap"
    summary = write_run_outputs(mcap, tmp_path, figures=False)
    assert summary["collision_free"], logs
    times = log_times(mcap)
    key = "supcov/hosts-realtime/%s"
    # The other robot host goes on. Not untouched: while the router still holds the cut host's link
    # (a lease or more), a put towards it can hold up the others (pauses of 0.15–3.9 s seen), so the
    # bound is two leases, not zero: what must not happen is the cut host holding the run for good.
    stall = longest_gap(times[key % "agent/t0/2/pose"])   # its pose carries its command (wire schema 3)
    assert stall < 2 * NODE_LEASE_MS / 1000, logs
    lost = {d["agent"] for d in summary["lost_agents"]}
    for i in (0, 1):
        stats = times[key % f"stats/agent/t0/{i}"]
        assert any(t > t_up for t in stats), f"agent t0/{i} never reported after the link came back\n{logs}"
        back = min(t for t in stats if t > t_down + 0.9) - t_up  # first report after the outage began
        cmds = times.get(key % f"agent/t0/{i}/pose", [])
        resumed = any(t > t_up for t in cmds)
        assert resumed or f"t0/{i}" in lost, f"agent t0/{i} neither resumed nor was declared lost\n{logs}"
        print(f"agent t0/{i}: reports again {back:+.2f} s after the link came back; "
              f"{'commands resumed' if resumed else 'declared lost (its robot stopped), commands did not resume'}")
    print(f"link ({side}) down for {down_s:g} s; every host done {t_end - t_up:.1f} s after it came back; "
          f"lost {sorted(lost)} at t={[d['t'] for d in summary['lost_agents']]} s simulated "
          f"(outage from about t=6 s); deadline misses {summary['deadline_misses']}, "
          f"dropped {summary['dropped_messages']}; longest pause of the other host's commands {stall:.2f} s")

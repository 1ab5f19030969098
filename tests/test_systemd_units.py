"""deploy/systemd: one unit per role; each parses, keeps the keys the deployment relies on, and starts a
valid ``supcov`` command line (expanded as systemd expands it, parsed by the real argparse)."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from supcov.app.cli import build_parser
from supcov.node import node_config_from_namespace

SYSTEMD = Path(__file__).resolve().parents[1] / "deploy" / "systemd"
EXE = "/opt/supcov/bin/supcov"
# unit file -> (role sub-command, an instance name for templates)
UNITS = {
    "supcov-router.service": ("router", None),
    "supcov-world.service": ("world", None),
    "supcov-supervisor@.service": ("supervisor", "t0"),
    "supcov-agent@.service": ("agent", "2"),
    "supcov-recorder.service": ("record", None),
}


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> values (a key may repeat), as systemd reads them: comments, no continuation lines."""
    sections: dict[str, dict[str, list[str]]] = {}
    current = None
    for n, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        assert not line.endswith("\\"), f"{path.name}:{n}: continuation lines are not used here"
        m = re.fullmatch(r"\[([A-Za-z]+)\]", line)
        if m:
            current = sections.setdefault(m.group(1), {})
            continue
        assert current is not None and "=" in line, f"{path.name}:{n}: not 'Key=value' inside a section: {raw!r}"
        key, value = line.split("=", 1)
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


def read_env(path: Path) -> dict[str, str]:
    env = {}
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if line and not line.startswith("#"):
            key, value = line.split("=", 1)
            env[key] = value
    return env


def expand(exec_start: str, env: dict[str, str], instance: str | None) -> list[str]:
    """systemd's ExecStart expansion: %i the instance, ${VAR} inside one word, a whole-word $VAR split on white
    space (empty: no word at all)."""
    out = []
    for word in shlex.split(exec_start):
        if instance is not None:
            word = word.replace("%i", instance)
        assert "%" not in word, f"unexpanded specifier in {word!r}"
        m = re.fullmatch(r"\$([A-Za-z_][A-Za-z0-9_]*)", word)
        if m:
            assert m.group(1) in env, f"${m.group(1)} is not in supcov.env"
            out += env[m.group(1)].split()
            continue
        for name in re.findall(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}", word):
            assert name in env, f"${{{name}}} is not in supcov.env"
        out.append(re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}", lambda mm: env[mm.group(1)], word))
    return out


def test_one_unit_per_role_and_nothing_else():
    assert sorted(p.name for p in SYSTEMD.glob("*.service")) == sorted(UNITS)


@pytest.mark.parametrize("unit", sorted(UNITS))
def test_unit_keeps_the_keys_the_deployment_relies_on(unit):
    s = parse_unit(SYSTEMD / unit)
    assert set(s) == {"Unit", "Service", "Install"}
    svc = s["Service"]
    assert svc["Restart"] == ["on-failure"]
    assert svc["EnvironmentFile"] == ["/etc/supcov/supcov.env"]
    assert svc["KillSignal"] == ["SIGINT"], "SIGINT is the roles' clean stop (the recorder finishes its file)"
    assert svc["RestartPreventExitStatus"] == ["2"], "bad arguments are not retried forever"
    assert len(svc["ExecStart"]) == 1 and svc["ExecStart"][0].startswith(EXE + " ")
    assert s["Install"]["WantedBy"] == ["multi-user.target"]
    assert unit.endswith("@.service") == (UNITS[unit][1] is not None)


@pytest.mark.parametrize("tls", [False, True])
@pytest.mark.parametrize("unit", sorted(UNITS))
def test_exec_start_is_a_valid_supcov_command_line(unit, tls, tmp_path):
    role, instance = UNITS[unit]
    env = read_env(SYSTEMD / "supcov.env")
    certs = tmp_path / "tls"   # stands for /etc/supcov/tls: the roles check that its ca.pem exists
    if tls:
        certs.mkdir()
        (certs / "ca.pem").write_text("")
        env.update(SUPCOV_TLS=f"--certs {certs}", SUPCOV_ROUTER="tls/192.0.2.10:7448",
                   SUPCOV_NODE_OPTS="--seed 3 --time-mode realtime --speed 2")
    argv = expand(parse_unit(SYSTEMD / unit)["Service"]["ExecStart"][0], env, instance)
    assert argv[0] == EXE and argv[1] == role
    try:
        ns = build_parser().parse_args(argv[1:])
    except SystemExit as exc:  # argparse's way of refusing
        pytest.fail(f"{unit}: `supcov {' '.join(argv[1:])}` is refused by the parser (status {exc.code})")
    if role == "router":
        assert ns.zenoh_config == env["SUPCOV_ROUTER_CONFIG"]
        return
    cfg = node_config_from_namespace(ns)   # the roles' own checks of run id, root, Zenoh arguments
    assert cfg.run_id == env["SUPCOV_RUN_ID"]
    assert ns.scenario == env["SUPCOV_SCENARIO"] and ns.run_id == env["SUPCOV_RUN_ID"]
    assert ns.connect == [env["SUPCOV_ROUTER"]]
    assert ns.certs == (str(certs) if tls else None)
    if tls:
        assert ns.seed == 3 and ns.time_mode == "realtime" and ns.speed == 2.0
    if role == "record":
        assert ns.cont and ns.output == env["SUPCOV_OUT"], "a restarted recorder must continue, never replace"
    if role == "world":
        assert ns.expect_recorder
    if role == "supervisor":
        assert ns.team == instance
    if role == "agent":
        assert ns.team == env["SUPCOV_TEAM"] and ns.agent == int(instance)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed here")
def test_systemd_analyze_verify_accepts_every_unit(tmp_path):
    """systemd's own parser: no unknown key, no bad value (the executable pointed at this checkout's supcov)."""
    exe = Path(sys.executable).with_name("supcov")
    assert exe.is_file(), exe
    files = []
    for unit, (_, instance) in UNITS.items():
        name = unit.replace("@.", f"@{instance}.") if instance else unit
        text = (SYSTEMD / unit).read_text(encoding="utf-8").replace(EXE, str(exe))
        (tmp_path / name).write_text(text, encoding="utf-8")
        files.append(str(tmp_path / name))
    res = subprocess.run(["systemd-analyze", "verify", "--man=no", *files], capture_output=True, text=True,
                         timeout=60)
    ours = [ln for ln in (res.stdout + res.stderr).splitlines() if str(tmp_path) in ln or "supcov-" in ln]
    assert res.returncode == 0 and not ours, res.stdout + res.stderr

"""A secure run's private keys never reach the disk (supcov.security.keyfds).

Before: `supcov run --secure` wrote every identity's key to `<run>/certs/<name>.key` and deleted them
only once the run was over, so during the run whoever could read the run folder could sign as the
recorder or connect as any process, and a SIGKILLed launcher left all of them behind for good.
Now each key lives in a sealed memory file that only its own process inherits; a restarted child
inherits the same one.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from supcov.security.signing import verify_recording

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_helpers import wait_for, wait_run_info  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data"
CLI = [sys.executable, "-m", "supcov.app.cli"]


def tiny(tmp_path: Path, goal: float) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text((DATA / "tiny.toml").read_text().replace("goal = 0.999", f"goal = {goal}"))
    return p


def key_material(run_dir: Path) -> list[str]:
    """Every file under ``run_dir`` that holds a private key (by name or by PEM content)."""
    out = []
    for p in run_dir.rglob("*"):
        if not p.is_file():
            continue
        try:
            data = p.read_bytes()
        except OSError:
            continue
        if p.suffix == ".key" or b"PRIVATE KEY-----" in data:
            out.append(str(p.relative_to(run_dir)))
    return out


def started(run_dir: Path) -> dict:
    """run.json, once the world has said every process is up (the run is under way)."""
    wait_run_info(run_dir)
    world_log = run_dir / "logs" / "world.log"
    wait_for(lambda: world_log.exists() and "starting lockstep run" in world_log.read_text(), 180,
             "the world to start the run")
    return json.loads((run_dir / "run.json").read_text())


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.timeout(400)
def test_no_private_key_is_ever_in_the_run_folder_not_even_after_a_sigkilled_launcher(tmp_path):
    run_dir = tmp_path / "run"
    launcher = subprocess.Popen([*CLI, "run", str(tiny(tmp_path, 0.999)), "--secure", "--out", str(run_dir),
                                 "--quiet", "--no-figures"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
    children: dict[str, int] = {}
    pgid = None
    try:
        info = started(run_dir)
        children, pgid = info["children"], info["process_group"]
        # Mid-run: certificates in the folder, no key; each child reads its own from an inherited descriptor.
        assert sorted(p.name for p in (run_dir / "certs").glob("*.pem"))
        assert key_material(run_dir) == []
        argv = Path(f"/proc/{children['recorder']}/cmdline").read_bytes().split(b"\0")
        assert argv[argv.index(b"--key") + 1].startswith(b"/proc/self/fd/"), argv
        os.kill(launcher.pid, signal.SIGKILL)
        launcher.wait(timeout=30)
        # The children notice their launcher is gone and stop; their keys go with them.
        wait_for(lambda: not any(alive(p) for p in children.values()), 120, "every child to stop")
        assert key_material(run_dir) == []
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        if pgid is not None and any(alive(p) for p in children.values()):
            os.killpg(pgid, signal.SIGKILL)


@pytest.mark.timeout(400)
def test_a_restarted_child_of_a_secure_run_gets_its_key_again(tmp_path):
    """`--restart` in a secure run: the SIGKILLed agent's new process inherits the same in-memory key."""
    run_dir = tmp_path / "run"
    launcher = subprocess.Popen([*CLI, "run", str(tiny(tmp_path, 0.3)), "--secure", "--restart", "--out",
                                 str(run_dir), "--quiet", "--no-figures", "--timeout", "300"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        info = started(run_dir)
        victim = info["children"]["agent/t0/1"]
        os.kill(victim, signal.SIGKILL)
        wait_for(lambda: json.loads((run_dir / "run.json").read_text())["children"]["agent/t0/1"] != victim, 120,
                 "a new agent/t0/1 process")
        out, err = launcher.communicate(timeout=330)
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGINT)
            launcher.wait(timeout=60)
    assert launcher.returncode == 0, err[-3000:]
    s = json.loads((run_dir / "summary.json").read_text())
    assert [r["process"] for r in s["restarts"]] == ["agent/t0/1"], s["restarts"]
    assert s["goal_reached"]
    assert verify_recording(run_dir / "run.mcap").status == "valid"
    assert key_material(run_dir) == []

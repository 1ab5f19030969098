"""One flag scheme across commands: the README's table, its command lines and the old spellings,
all checked with the real ``supcov`` parser (no process is started)."""

from __future__ import annotations

import argparse
import functools
import os
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from supcov.app.cli import build_parser

ROOT = Path(__file__).resolve().parents[3]
README = ROOT / "README.md"
DOCS = [README, ROOT / "deploy" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FOLDER_COMMANDS = {"sim", "run", "report"}                           # --out DIR
FILE_COMMANDS = {"record", "export", "recover", "acl", "bench"}      # -o/--output FILE
ZENOH_MODES = {"peer", "client", "router"}

# The fewest arguments each command needs, so that one flag at a time can be tried on it.
MINIMAL = {
    "sim": [], "run": [], "report": ["r.mcap"], "info": ["r.mcap"], "replay": ["r.mcap"],
    "export": ["r.mcap"], "recover": ["r.mcap"], "acl": ["default"], "certs": ["d", "default"],
    "bench": ["coverage"], "router": [], "scenarios": [],
    "world": ["default"], "record": ["default"], "view": ["default"],
    "agent": ["default", "--team", "t0", "--agent", "0"], "supervisor": ["default", "--team", "t0"],
}
# A value to try for each flag of the README's table, and what the namespace must then hold.
TRY = {
    "--time-mode": (["realtime"], "time_mode", "realtime"),
    "--mode": (["peer"], "mode", "peer"),
    "--connect": (["tcp/127.0.0.1:7999"], "connect", ["tcp/127.0.0.1:7999"]),
    "--listen": (["tcp/127.0.0.1:7999"], "listen", ["tcp/127.0.0.1:7999"]),
    "--config": (["z.json5"], "zenoh_config", "z.json5"),
    "--certs": (["certs"], "certs", "certs"),
    "--out": (["some/dir"], "out", "some/dir"),
    "-o": (["some.file"], "output", "some.file"),
    "--output": (["some.file"], "output", "some.file"),
    "--seed": (["7"], "seed", 7),
    "--strategy": (["switching"], "strategy", "switching"),
    "--planner": (["dwell"], "planner", "dwell"),
}


@functools.lru_cache(maxsize=1)
def parser() -> argparse.ArgumentParser:
    return build_parser()   # the real one, built once (0.7 s): parse_args leaves it as it was


def parse(capsys, argv: list[str]) -> tuple[argparse.Namespace, str]:
    """The namespace the real parser builds, and what it printed on stderr."""
    capsys.readouterr()
    ns = parser().parse_args(argv)
    return ns, capsys.readouterr().err


def subparsers() -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def flag_table() -> list[tuple[list[str], list[str]]]:
    """(flags, commands) of every row of the README's flag table."""
    block = re.search(r"## Flags every command spells the same way\n\n(\|.*?)\n\n", README.read_text(), re.S)
    assert block, "README has no flag table"
    rows = []
    for line in block.group(1).splitlines()[2:]:
        flag_cell, _, on_cell = [c.strip() for c in line.strip("|").split(" | ")]
        flags = [f.split()[0] for f in re.findall(r"`([^`]+)`", flag_cell)]
        commands = re.findall(r"`([a-z]+)`", on_cell)
        rows.append((flags, commands))
    return rows


def test_the_flag_table_names_only_commands_that_exist_and_tries_every_flag():
    rows = flag_table()
    assert len(rows) >= 6
    known = set(subparsers())
    for flags, commands in rows:
        assert commands and set(commands) <= known, commands
        assert set(flags) <= set(TRY), flags


@pytest.mark.parametrize("row", range(6))
def test_every_command_of_a_flag_table_row_takes_its_flags_with_that_meaning(row, capsys):
    flags, commands = flag_table()[row]
    for command in commands:
        for flag in flags:
            values, dest, want = TRY[flag]
            ns, err = parse(capsys, [command, *MINIMAL[command], flag, *values])
            assert getattr(ns, dest) == want, (command, flag)
            assert err == "", (command, flag, err)   # a current spelling, not a deprecated one


def _visible(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {o: a for a in p._actions for o in a.option_strings if a.help != argparse.SUPPRESS}


def test_no_command_uses_a_flag_of_the_scheme_for_anything_else():
    """--out is a folder only where the table says, -o a file, --mode never the time mode."""
    for name, p in subparsers().items():
        flags = _visible(p)
        assert ("--out" in flags) == (name in FOLDER_COMMANDS), name
        assert ("-o" in flags) == ("--output" in flags) == (name in FILE_COMMANDS), name
        if "-o" in flags:
            assert flags["-o"] is flags["--output"] and flags["-o"].dest == "output"
        if "--mode" in flags:
            assert set(flags["--mode"].choices) == ZENOH_MODES, name
        if "--time-mode" in flags:
            assert set(flags["--time-mode"].choices) == {"lockstep", "realtime"}, name


# The old spellings, each beside its new one: the same namespace, and one line on stderr.
LEGACY = [
    (["run", "--mode", "realtime"], ["run", "--time-mode", "realtime"], "--mode realtime", "--time-mode realtime"),
    (["run", "--mode", "lockstep"], ["run", "--time-mode", "lockstep"], "--mode lockstep", "--time-mode lockstep"),
    (["record", "default", "--out", "r.mcap"], ["record", "default", "-o", "r.mcap"], "--out r.mcap",
     "--output r.mcap"),
    (["acl", "default", "--out", "r.json5"], ["acl", "default", "--output", "r.json5"], "--out r.json5",
     "--output r.json5"),
    (["bench", "speed", "--out", "b.json"], ["bench", "speed", "-o", "b.json"], "--out b.json", "--output b.json"),
    (["report", "r.mcap", "-o", "rep"], ["report", "r.mcap", "--out", "rep"], "-o rep", "--out rep"),
    (["export", "--foxglove", "r.mcap", "-o", "f.mcap"], ["export", "r.mcap", "-o", "f.mcap"], None, None),
]


@pytest.mark.parametrize("old,new,old_text,new_text", LEGACY)
def test_an_old_spelling_means_what_the_new_one_means_and_says_so(old, new, old_text, new_text, capsys):
    ns_old, err_old = parse(capsys, old)
    ns_new, err_new = parse(capsys, new)
    assert ns_old.func.__qualname__ == ns_new.func.__qualname__   # rebuilt per parser: compare by name
    assert {k: v for k, v in vars(ns_old).items() if k != "func"} == {k: v for k, v in vars(ns_new).items()
                                                                       if k != "func"}
    assert err_new == ""
    if old_text is None:   # accepted as it is (export's only format)
        assert err_old == ""
    else:
        assert err_old == f"supcov: {old_text} is deprecated; use {new_text}\n"


def test_run_with_the_old_mode_flag_starts_in_the_time_mode_it_names(capsys):
    ns, _ = parse(capsys, ["run", "--mode", "realtime", "--speed", "3"])
    assert ns.time_mode == "realtime" and not hasattr(ns, "mode")
    ns, _ = parse(capsys, ["run"])
    assert ns.time_mode == "lockstep"


def test_a_bad_seed_is_refused_by_the_parser_in_one_line(capsys):
    for argv in (["sim", "--seed", "-1"], ["run", "--seed", "x"], ["agent", "default", "--team", "t0", "--agent", "0",
                                                                    "--seed", "-3"]):
        with pytest.raises(SystemExit) as exc:
            parser().parse_args(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "argument --seed:" in err and "Traceback" not in err


# --------------------------------------------------------------------------- the docs' command lines

PLACEHOLDERS = [("tcp/HOST:PORT", "tcp/127.0.0.1:7447"), ("runs/<run>/", "runs/r/"), ("<run>", "r")]


def documented_commands() -> list[tuple[str, list[str]]]:
    """Every `supcov ...` command in a sh code block of the README, deploy/README.md and docs/."""
    found = []
    for doc in DOCS:
        for block in re.findall(r"```sh\n(.*?)```", doc.read_text(encoding="utf-8"), re.S):
            text = block.replace("\\\n", " ")
            for line in text.splitlines():
                for part in re.split(r"\s*(?:&&|\|\||;|\|)\s*", line.split(" #", 1)[0].strip()):
                    if part.startswith("supcov "):
                        for old, new in PLACEHOLDERS:
                            part = part.replace(old, new)
                        argv = shlex.split(part.split(" > ", 1)[0])[1:]
                        found.append((f"{doc.relative_to(ROOT)}: {part}", argv))
    return found


def test_the_docs_show_commands_of_every_kind():
    commands = {argv[0] for _, argv in documented_commands() if argv}
    assert {"sim", "run", "replay", "export", "recover", "report", "info", "view", "acl", "certs", "agent",
            "router", "scenarios"} <= commands


@pytest.mark.parametrize("where,argv", documented_commands(), ids=lambda v: v if isinstance(v, str) else "")
def test_every_documented_command_line_parses_with_the_current_spellings(where, argv, capsys):
    try:
        ns, err = parse(capsys, argv)
    except SystemExit as exc:   # argparse's own error: the documented line is wrong
        pytest.fail(f"{where}: {capsys.readouterr().err.strip() or exc}")
    assert err == "", f"{where}: {err}"   # no deprecation line: the docs show the new spellings
    assert callable(ns.func)


def _launched(*args: str) -> list[list[str]]:
    """The command lines deploy/launch-hosts.sh starts (each role is `echo`, so it exits at once)."""
    res = subprocess.run(["bash", str(ROOT / "deploy" / "launch-hosts.sh"), *args], capture_output=True, text=True,
                         timeout=30, env=dict(os.environ, SUPCOV="echo supcov"))
    assert res.returncode == 0, res.stderr
    return [shlex.split(line)[1:] for line in res.stdout.splitlines()]


@pytest.mark.timeout(60)
def test_every_command_line_of_the_deploy_script_parses_with_the_current_spellings(capsys):
    # The router alone: on a host with other roles the script stops its router once they are done, which
    # with `echo` roles can be before the router's own echo has run.
    run = ("--", "default", "lab1", "tcp/127.0.0.1:7447", "--seed", "3", "--time-mode", "realtime", "--speed", "2")
    lines = _launched("router", *run) + _launched("world", "record:lab1.mcap", "supervisor:t0", "agent:t0:0", *run)
    assert sorted(argv[0] for argv in lines) == ["agent", "record", "router", "supervisor", "world"]
    for argv in lines:
        ns, err = parse(capsys, argv)
        assert err == "", (argv, err)
        if argv[0] != "router":
            assert ns.time_mode == "realtime" and ns.seed == 3 and ns.run_id == "lab1"
        if argv[0] == "record":
            assert ns.output == "lab1.mcap"

"""A process of a run imports what its role needs, not every command's modules.

Each agent, world and supervisor process is started as ``python -m supcov.app.cli <role> ...``;
building the whole command line there imported the recorder's MCAP code, the certificate code
(cryptography) and the view's Foxglove schemas into every one of them (about 16 MB and 0.6 s
of imports per process), and the benchmarks' module its process pool (multiprocessing).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from supcov.app.cli import ROLES, build_parser

# Modules a plain (not secure) agent, world or supervisor never uses.
FOREIGN = ("mcap", "zstandard", "cryptography", "supcov.mcap_io", "supcov.analysis", "supcov.viewer",
           "supcov.security.certs", "supcov.app.launch", "matplotlib",
           # the benchmarks' process pool: about 3.6 MB resident in each of 100 agent processes
           "supcov.app.bench", "multiprocessing", "concurrent.futures.process")

PROBE = ("import json, runpy, sys\n"
         "sys.argv = ['supcov', sys.argv[1], '--help']\n"
         "try:\n"
         "    runpy.run_module('supcov.app.cli', run_name='__main__')\n"
         "except SystemExit:\n"
         "    pass\n"
         "import {module}\n"
         f"print(json.dumps(sorted(m for m in sys.modules if m in {FOREIGN!r})))\n")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("role", ["agent", "world", "supervisor"])
def test_a_role_process_imports_no_other_commands_modules(role):
    module = ROLES[role][0]
    out = subprocess.run([sys.executable, "-c", PROBE.format(module=module), role], capture_output=True, text=True,
                         timeout=100, check=True)
    assert "usage: supcov " + role in out.stdout  # the role's own command line was built and asked for help
    assert json.loads(out.stdout.splitlines()[-1]) == []


def _sub(parser, role):
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices[role]


@pytest.mark.parametrize("role", sorted(ROLES))
def test_a_role_alone_has_the_same_command_line_as_in_the_whole_parser(role):
    assert _sub(build_parser(role), role).format_help() == _sub(build_parser(), role).format_help()

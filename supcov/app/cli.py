"""``supcov`` command line: one sub-command per use (sim, run, bench, roles, recordings).

Every sub-command validates its input before anything starts and reports a bad
scenario or argument as one line naming the problem (exit status 2).  Expected
failures later on (a path that cannot be written, a router that cannot listen or
cannot be reached) are one line too, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

from supcov.flags import add_output_file, add_time_mode, non_negative_int
from supcov import planners as planner_registry
from supcov import strategy as strategy_registry
from supcov.scenario import PLANNERS, STRATEGIES, ScenarioError


def add_scenario_arguments(p: argparse.ArgumentParser, *, strategy: bool = True) -> None:
    p.add_argument("scenario", nargs="?", default="default",
                   help="shipped scenario name (see `supcov scenarios`) or path to a .toml file (default: default)")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="seed (≥ 0) for drawn initial poses (default: the scenario's run.seed)")
    if strategy:
        p.add_argument("--strategy", choices=STRATEGIES, default="supervised",
                       help=f"control strategy (default: supervised). {strategy_registry.describe()}")
        p.add_argument("--planner", choices=PLANNERS, default=None,
                       help=f"deployment planner, overriding the scenario's policy.planner. {planner_registry.describe()}")


def _cmd_sim(ns: argparse.Namespace) -> int:
    from supcov.app.sim import run_sim

    return run_sim(ns.scenario, seed=ns.seed, strategy=ns.strategy, planner=ns.planner, out=ns.out,
                   figures=not ns.no_figures, quiet=ns.quiet)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _cmd_scenarios(ns: argparse.Namespace) -> int:
    from supcov.scenario import SCENARIO_ENV, parse_scenario, scenario_files

    files = scenario_files()
    if not files:
        print("no scenarios found (the package's supcov/scenarios is missing: reinstall supcov)", file=sys.stderr)
        return 1
    width = max(len(f.name) for f in files) + 2
    for f in files:
        try:
            sc = parse_scenario(f.read_text(), origin=f.location)
            what = f"{_plural(sc.n_agents, 'agent')}, {_plural(len(sc.teams), 'team')}: {sc.description}"
        except ScenarioError as exc:
            what = f"INVALID: {exc}"
        note = "   (not used: an earlier file has this name)" if f.shadowed else ""
        print(f"{f.name:<{width}}{what}\n{'':<{width}}{f.location}{note}")
    print(f"\nA name finds the first file of that name listed (folders in ${SCENARIO_ENV}, separated by {os.pathsep!r}, "
          "before the shipped ones); a path to a .toml file works too. To start your own: "
          "`supcov scenarios show default > mine.toml`, edit it, `supcov sim mine.toml`.")
    return 0


def _cmd_scenario_show(ns: argparse.Namespace) -> int:
    from supcov.scenario import find_scenario, resolve_scenario_path

    if ns.path_only:
        print(resolve_scenario_path(ns.name))
        return 0
    sys.stdout.write(find_scenario(ns.name).read_text())
    return 0


def _cmd_bench(ns: argparse.Namespace) -> int:
    from supcov.app.bench import run_coverage_bench
    from supcov.paths import check_writable

    problem = ns.output and check_writable(ns.output)
    if problem:  # before minutes of benchmarking, not after
        print(f"supcov bench: --output: {problem}", file=sys.stderr)
        return 2

    if ns.repeat is None:   # each benchmark's own default
        ns.repeat = 1 if ns.what == "ceiling" else 3
    if ns.what == "ceiling":
        from supcov.app.bench_ceiling import run_from_args as run_ceiling

        return run_ceiling(ns)
    if ns.what == "coverage":
        return run_coverage_bench(scenarios=ns.scenarios, seeds=ns.seeds, strategies=ns.strategies,
                                  out=ns.output, jobs=ns.jobs)
    if ns.what == "speed":
        from supcov.app.bench_speed import run_speed_bench

        if ns.repeat < 1 or (ns.ticks is not None and ns.ticks < 1):
            print("supcov bench speed: --repeat and --ticks must be >= 1", file=sys.stderr)
            return 2
        return run_speed_bench(repeat=ns.repeat, ticks=ns.ticks or 2000)
    if ns.what == "view":
        from supcov.app.bench_view import run_view_bench

        from supcov.app.bench_distributed import DEFAULT_AGENTS

        return run_view_bench(agents=ns.agents or list(DEFAULT_AGENTS), ticks=ns.ticks or 600, repeat=ns.repeat)
    if ns.what == "distributed":
        from supcov.app.bench_distributed import run_from_args

        return run_from_args(ns)
    if ns.what == "restart":
        from supcov.app.bench_restart import run_restart_bench

        if ns.repeat < 1 or (ns.ticks is not None and ns.ticks < 10):
            print("supcov bench restart: --repeat must be >= 1 and --ticks >= 10", file=sys.stderr)
            return 2
        return run_restart_bench(scenario=(ns.scenarios or ["default"])[0], ticks=ns.ticks or 600, repeat=ns.repeat)
    raise AssertionError(ns.what)


def _cmd_run(ns: argparse.Namespace) -> int:
    from supcov.app.launch import run_distributed

    return run_distributed(ns.scenario, mode=ns.time_mode, speed=ns.speed, seed=ns.seed, strategy=ns.strategy,
                           planner=ns.planner, out=ns.out, figures=not ns.no_figures, quiet=ns.quiet,
                           timeout=ns.timeout, secure=ns.secure, stall_timeout=ns.stall_timeout,
                           lost_timeout=ns.lost_timeout, view_port=ns.view, restart=ns.restart,
                           max_restarts=ns.max_restarts)


def _cmd_certs(ns: argparse.Namespace) -> int:
    from supcov.scenario import load_scenario
    from supcov.security.certs import CertError, run_identities, write_certs

    sc = load_scenario(ns.scenario)
    try:
        names = write_certs(ns.dir, run_identities(sc), router_hosts=ns.router_host or ("127.0.0.1", "localhost"))
    except CertError as exc:
        print(f"supcov certs: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"supcov certs: cannot write {ns.dir!r}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote ca.pem and {len(names)} certificates to {ns.dir}: {' '.join(names)}")
    return 0


def _cmd_acl(ns: argparse.Namespace) -> int:
    from supcov.keys import Keys
    from supcov.scenario import load_scenario
    from supcov.security.acl import ANY_RUN, render_router_config
    from supcov.zenoh_io import ZenohConfigError, check_endpoint

    sc = load_scenario(ns.scenario)
    try:
        if ns.run_id != ANY_RUN:
            Keys(run=ns.run_id, root=ns.root)
        else:
            Keys(run="x", root=ns.root)
        check_endpoint(ns.listen, "--listen")
        if not ns.listen.startswith("tls/"):
            raise ValueError(f"--listen {ns.listen!r}: the router listens on tls/ only")
    except (ValueError, ZenohConfigError) as exc:
        print(f"supcov acl: {exc}", file=sys.stderr)
        return 2
    args = [ns.scenario] + (["--run-id", ns.run_id] if ns.run_id != ANY_RUN else []) + \
        (["--root", ns.root] if ns.root != "supcov" else []) + ["--certs-dir", ns.certs_dir, "--listen", ns.listen]
    text = render_router_config(sc, command="supcov acl " + " ".join(args), run_id=ns.run_id, root=ns.root,
                                certs_dir=ns.certs_dir, listen=ns.listen)
    if ns.output is None:
        sys.stdout.write(text)
        return 0
    try:
        with open(ns.output, "w", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as exc:
        print(f"supcov acl: cannot write {ns.output!r}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


def _role(module: str) -> tuple[Callable, Callable]:
    """(add_arguments, run_from_args) of a role's node module, imported on use."""
    import importlib

    mod = importlib.import_module(module)
    return mod.add_arguments, mod.run_from_args


ROLES = {
    "world": ("world.node", "the world: unicycle kinematics and sensors of every robot, the clock"),
    "agent": ("agent.node", "one agent: control laws and feedback linearisation for one robot"),
    "supervisor": ("supervisor.node", "one team's supervisor: coverage, modes, deployments, team exchange"),
    "record": ("recorder.node", "the recorder: every message of a run into an MCAP file"),
    "view": ("supcov.viewer", "the live view: a run or a replay served to Foxglove over its WebSocket protocol "
             "(subscribes only; ws://127.0.0.1:8765 by default)"),
}


def _cmd_role(ns: argparse.Namespace) -> int:
    from supcov.node import entry_point

    return entry_point(ns.role_run, ns)


def _cmd_router(ns: argparse.Namespace) -> int:
    from supcov.zenoh_io import run_router

    return run_router(ns, "supcov router")


def _add_role(sub, role: str) -> None:
    module, text = ROLES[role]
    p = sub.add_parser(role, help=f"run {text} (one process, for multi-host layouts)", description=text)
    add_arguments, run_from_args = _role(module)
    add_arguments(p)
    p.set_defaults(func=_cmd_role, role_run=run_from_args)


def build_parser(only_role: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with ``only_role`` (a key of :data:`ROLES`) only that role's command.

    A process of a run (``supcov agent ...``, started by the launcher) needs only its own
    command: building every one imports every command's modules (the recorder's MCAP and
    certificate code, the view's Foxglove schemas), about 16 MB and 0.6 s per process, times
    every process of a run.
    """
    parser = argparse.ArgumentParser(prog="supcov", description="Supervised dynamic coverage control of multi-robot "
                                     "teams: simulate, run as processes over Zenoh, record, replay and analyse.")
    from supcov import __version__
    parser.add_argument("--version", action="version", version=f"supcov {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    if only_role is not None:
        _add_role(sub, only_role)
        return parser

    p = sub.add_parser("sim", help="run a scenario in one process (the reference engine) and write a run folder",
                       description="Run a scenario in one process with the reference engine; print a summary table "
                       "and write summary.json and figures to a run folder. Exit status 1 if the goal was not "
                       "reached within run.t_max.")
    add_scenario_arguments(p)
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder (default: runs/<scenario>-<strategy>-s<seed>-<time>)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd_sim)

    p = sub.add_parser("run", help="run a scenario as separate processes over Zenoh, recorded to MCAP",
                       description="Start a local Zenoh router, the recorder, one supervisor per team, one process "
                       "per agent and the world; show progress; restart a process that dies (with --restart); stop everything on completion, Ctrl-C or when a required process dies for good; "
                       "write the MCAP file, summary.json and figures to a run folder. "
                       "Exit status 1 on failure or when the goal was not reached, 130 when interrupted.")
    add_scenario_arguments(p)
    add_time_mode(p, legacy_mode=True,
                  help="lockstep: deterministic, as fast as the processes go (equals `supcov sim`); realtime: "
                  "wall clock × --speed, latest command held, deadline misses counted (default: lockstep; the "
                  "old spelling --mode still works)")
    p.add_argument("--speed", type=float, default=1.0, help="realtime: simulated seconds per wall second (default 1)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder (default: runs/<scenario>-<strategy>-s<seed>-<time>)")
    p.add_argument("--timeout", type=float, default=None, help="stop (and fail) after this many wall seconds")
    p.add_argument("--lost-timeout", type=float, default=30.0,
                   help="lockstep: s of silence after which a starved process (its lease expired, its connection "
                   "still open) is declared lost; a closed connection is declared lost at once (default 30)")
    p.add_argument("--stall-timeout", type=float, default=None,
                   help="fail the run when no tick completes for this many wall seconds, naming who waits for "
                   "whom (default: --lost-timeout + 30)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--secure", action="store_true",
                   help="mutual TLS and least-privilege access control: a fresh CA and one certificate per process "
                   "in <run folder>/certs/ (private keys only in memory, each child given its own), the router on tls/ "
                   "only with an ACL generated from the scenario")
    p.add_argument("--view", type=int, default=None, metavar="PORT",
                   help="also serve the run live to Foxglove on ws://127.0.0.1:PORT (`supcov view` as a child)")
    p.add_argument("--restart", action=argparse.BooleanOptionalAction, default=False,
                   help="restart a dead agent, supervisor, world or recorder after a short backoff; it resumes "
                   "from its checkpoint in <run folder>/state/; every process then checkpoints every tick, which "
                   "costs lockstep wall time (see `supcov bench restart`) (default: off: a dead required process "
                   "stops the run, a dead agent stays lost)")
    p.add_argument("--max-restarts", type=int, default=5,
                   help="restarts allowed per process; one more death is handled as with --no-restart (default 5)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("certs", help="write a private CA and one certificate per process of a scenario's run",
                       description="Write DIR/ca.pem and, for the router and every process of a run of SCENARIO, "
                       "DIR/<name>.pem and DIR/<name>.key (mode 0600). Names: router, world, recorder, launcher, "
                       "supervisor-<team>, agent-<team>-<i>; the common name is the identity the router's access "
                       "control knows. The CA key is not kept. Copy ca.pem and a process's own pair to its host.")
    p.add_argument("dir", help="directory to write (created if missing; existing files are replaced)")
    p.add_argument("scenario", help="shipped scenario name or .toml path (which teams and agents need certificates)")
    p.add_argument("--router-host", action="append", metavar="ADDR",
                   help="IP address or DNS name clients dial to reach the router, repeatable (the router "
                   "certificate names them; default: 127.0.0.1 and localhost)")
    p.set_defaults(func=_cmd_certs)

    p = sub.add_parser("acl", help="print the router config (mTLS + least-privilege ACL) for a scenario",
                       description="Generate a Zenoh router config for SCENARIO: mutual TLS only on --listen, "
                       "scouting off, and an access_control section in which each identity may publish only its "
                       "own keys and subscribe only to the exact keys it needs; everything else is denied. "
                       "deploy/zenoh/router-tls-acl.json5 is this command's output.")
    p.add_argument("scenario", help="shipped scenario name or .toml path")
    p.add_argument("--run-id", default="*", help="run id the rules are for (default: * = any run)")
    p.add_argument("--root", default="supcov", help="key expression root (default: supcov)")
    p.add_argument("--certs-dir", default="/etc/supcov/tls",
                   help="where the router finds ca.pem, router.pem, router.key (default: /etc/supcov/tls)")
    p.add_argument("--listen", default="tls/127.0.0.1:7447", help="the router's tls/ endpoint (default: "
                   "tls/127.0.0.1:7447)")
    add_output_file(p, help="write the config to FILE instead of standard output")
    p.set_defaults(func=_cmd_acl)

    for role in ROLES:
        _add_role(sub, role)

    from supcov.node import NODE_LEASE_MS
    from supcov.zenoh_io import ROUTER_DESCRIPTION, add_router_arguments

    p = sub.add_parser("router", help="run a Zenoh router (for multi-host layouts)", description=ROUTER_DESCRIPTION)
    # The nodes' lease, so that a busy router is not taken for a dead one sooner than a busy node.
    add_router_arguments(p, lease_ms=NODE_LEASE_MS)
    p.set_defaults(func=_cmd_router)

    from supcov.app import postrun, replay, report

    postrun.register(sub)
    replay.register(sub)
    report.register(sub)

    p = sub.add_parser("scenarios", help="list the scenarios and where each file is; print one to copy and edit",
                       description="List every scenario a name can stand for: its name, agents, teams and "
                       "description, and the file it is read from (the shipped ones are inside the installed "
                       "package; folders in $SUPCOV_SCENARIOS come first). `supcov scenarios show NAME` prints a "
                       "file, to copy and edit; every key in it is commented with its unit.")
    p.set_defaults(func=_cmd_scenarios)
    actions = p.add_subparsers(dest="scenarios_action", metavar="ACTION")
    q = actions.add_parser("list", help="list them (the default)", description="List the scenarios and their files.")
    q.set_defaults(func=_cmd_scenarios)
    q = actions.add_parser("show", help="print one scenario file (to copy and edit)",
                           description="Print the TOML file a scenario name stands for, e.g. "
                           "`supcov scenarios show default > mine.toml`, then edit mine.toml and "
                           "`supcov sim mine.toml`.")
    q.add_argument("name", help="scenario name (see `supcov scenarios`)")
    q.add_argument("--path", dest="path_only", action="store_true", help="print only where the file is")
    q.set_defaults(func=_cmd_scenario_show)

    # Here, not at the top: a role process (agent, world, ...) builds only its own command, and bench's
    # imports (multiprocessing for its process pool, statistics) cost each of them about 3.6 MB resident.
    from supcov.app.bench import DEFAULT_ROWS

    p = sub.add_parser("bench", help="benchmarks (printed side by side, medians over seeds)")
    p.add_argument("what", choices=["coverage", "speed", "distributed", "view", "restart", "ceiling"],
                   help="coverage: strategies × scenarios × seeds; speed: in-process speed, the agent step's (2,)-array and float forms side by side, and grid-size scaling; "
                   "distributed: processes over Zenoh against in-process, and realtime deadline misses; view: the "
                   "same lockstep run with and without `--view` and a subscribed Foxglove client; restart: the same "
                   "lockstep run with and without --restart, and each role's checkpoint size and time per tick "
                   "(the first of --scenarios, default `default`, cut to --ticks, default 600); ceiling: the real "
                   "distributed run beside the same processes whose roles only exchange its messages (--variants "
                   "null: no codec, codec: decoding and encoding them), ticks/s, misses and CPU per tick side by side")
    p.add_argument("--repeat", type=int, default=None,
                   help="speed, distributed, view, restart: runs per measurement (default 3); ceiling: (default 1)")
    p.add_argument("--scenarios", nargs="+", default=None, help="scenario names (default: all shipped)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default: 0 1 2)")
    p.add_argument("--strategies", nargs="+", default=None,
                   help=f"rows as strategy[/planner], strategy one of {', '.join(STRATEGIES)}, planner one of "
                   f"{', '.join(PLANNERS)}; e.g. supervised/nearest switching (default: {' '.join(DEFAULT_ROWS)})")
    p.add_argument("--jobs", type=int, default=2, help="parallel runs (default: 2, one per core)")
    add_output_file(p, help="also write the results as JSON to FILE")
    from supcov.app.bench_distributed import add_arguments as add_distributed_arguments

    p.add_argument("--ticks", type=int, default=None,
                   help="ticks per run: distributed, lockstep (default: 300 up to 16 agents, 4800/N beyond, ≥ 60); "
                   "ceiling, lockstep (default: 300 up to 4 agents, 3200/N beyond, ≥ 60); "
                   "view and restart (default 600); speed, of each domain size and of each agent-step form (default 2000)")
    add_distributed_arguments(p, skip=("--output", "--repeat", "--ticks"))
    from supcov.app.bench_ceiling import VARIANTS

    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS),
                   help="ceiling: which ceiling runs beside each real one (default: null codec)")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args and args[0] == "ceiling-role":
        # A role process of `supcov bench ceiling` (forked from the run's fork server like any role): not a
        # command of its own for users, so not in the help.
        from supcov.app.ceiling import role_main

        return role_main(list(args[1:]))
    parser = build_parser(args[0] if args and args[0] in ROLES else None)
    ns = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = ns.func
    try:
        return func(ns)
    except ScenarioError as exc:
        print(f"supcov: bad scenario: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("supcov: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `supcov info FILE | head`: the reader left; that is not an error
        sys.stderr = open(os.devnull, "w")
        return 0
    except OSError as exc:  # a path that cannot be read or written, a full disk, ...
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"supcov {ns.command}: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        zio = sys.modules.get("supcov.zenoh_io")  # not loaded: cannot be one of its errors
        if zio is not None and isinstance(exc, zio.ZenohConfigError):
            print(f"supcov {ns.command}: {exc}", file=sys.stderr)
            return 2
        if zio is not None and isinstance(exc, zio.ZenohIOError):
            print(f"supcov {ns.command}: {exc}", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())

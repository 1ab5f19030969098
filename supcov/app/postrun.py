"""After the run: ``supcov info``, ``supcov recover`` and ``supcov export`` on a recording.

``info`` summarises a file like ``ros2 bag info`` (finished or not); ``recover``
rewrites an unfinished file (recorder killed) as a finished one; ``export``
writes a JSON MCAP file that Foxglove opens without extensions
(:mod:`supcov.analysis.foxglove`).  :func:`register` adds the three sub-commands to
the ``supcov`` parser.  Every failure is one line on stderr naming the file and the
problem: exit status 2 for a bad input or output argument, 1 when writing fails.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

# The MCAP, codec and export modules are imported on use: `supcov --help` and the other
# sub-commands do not pay for them (register() runs whenever the parser is built).
from supcov.flags import add_legacy_positional_output, add_output_file
from supcov.keys import DEFAULT_ROOT, Keys

__all__ = ["CommandError", "cmd_export", "cmd_info", "cmd_recover", "format_full_info", "format_run_info",
           "info_dict", "register"]

# Metadata records shown in their own readable section; anything else is listed as is.
_KNOWN_RECORDS = ("supcov", "scenario", "recorder", "recovery", "export", "segments")
_VERSIONS = (("supcov_version", "supcov"), ("zenoh_version", "eclipse-zenoh"), ("mcap_version", "mcap"),
             ("numpy_version", "numpy"), ("msgpack_version", "msgpack"), ("python_version", "Python"))


class CommandError(Exception):
    """A failure to report as one line; ``status`` is the exit status."""

    def __init__(self, message: str, status: int = 2):
        super().__init__(message)
        self.status = status


# ---------------------------------------------------------------------------
# info

def _keys_of(meta: Mapping[str, Mapping[str, str]]) -> Keys | None:
    run = meta.get("supcov", {})
    try:
        return Keys(run=run.get("run_id", ""), root=run.get("root", DEFAULT_ROOT))
    except ValueError:
        return None


def _kinds(info: Mapping[str, Any], keys: Keys | None) -> dict[str, dict[str, Any]]:
    """Messages per wire kind (pose, state, ...): count, keys, rate in Hz of wall time (all keys together)."""
    from supcov import wire

    out: dict[str, dict[str, Any]] = {}
    dur = info["duration_s"]
    for key, v in info["keys"].items():
        ki = wire.kind_of_key(keys, key) if keys is not None else None
        kind = ki.kind if ki is not None else "other"
        d = out.setdefault(kind, {"count": 0, "keys": 0, "rate_hz": None})
        d["count"] += v["count"]
        d["keys"] += 1
    for d in out.values():
        d["rate_hz"] = d["count"] / dur if dur > 0 else None
    order = {k: i for i, k in enumerate(wire.KINDS)}
    return dict(sorted(out.items(), key=lambda kv: order.get(kv[0], len(order))))


def _scenario_summary(toml: str) -> dict[str, Any] | None:
    from supcov.scenario import ScenarioError, parse_scenario

    try:
        sc = parse_scenario(toml, origin="metadata")
    except ScenarioError as exc:
        return {"error": str(exc)}
    x0, y0, x1, y1 = sc.domain.bounds
    return {"name": sc.name, "description": sc.description, "agents": sc.n_agents,
            "teams": {t.name: t.size for t in sc.teams}, "domain_m": [x1 - x0, y1 - y0], "cell_m": sc.domain.cell,
            "dt_s": sc.run.dt, "t_max_s": sc.run.t_max, "goal": sc.run.goal, "digest": sc.digest()}


def info_dict(path: str | os.PathLike[str]) -> dict[str, Any]:
    """:func:`supcov.mcap_io.mcap_info` plus ``status`` ("finished" / "unfinished"), ``kinds`` (per
    message kind) and ``run`` (the run's metadata, readable: scenario, ids, versions)."""
    from supcov.mcap_io import mcap_info

    info = mcap_info(path)
    meta = info.get("metadata") or {}
    run = dict(meta.get("supcov", {}))
    toml = meta.get("scenario", {}).get("toml")
    info["status"] = "finished" if info["finished"] else "unfinished"
    if info.get("segments"):
        info["gaps"] = segment_gaps_of(path)
    info["kinds"] = _kinds(info, _keys_of(meta))
    info["run"] = {
        "run_id": run.get("run_id"), "scenario": run.get("scenario"), "mode": run.get("mode"),
        "seed": run.get("seed"), "strategy": run.get("strategy"), "planner": run.get("planner"),
        "speed": run.get("speed"),
        "versions": {label: run[key] for key, label in _VERSIONS if key in run},
        "platform": run.get("platform"),
        "scenario_info": _scenario_summary(toml) if toml else None,
    }
    return info


def payload_seq(payload: bytes) -> int | None:
    """The publisher's sequence number of a supcov payload (a msgpack map with ``seq``), or None.

    Garbage on the bus was recorded too: looked at within the codec's limits (supcov.invalid.peek)."""
    from supcov.invalid import peek

    m = peek(payload)
    seq = m.get("seq") if m is not None else None
    return seq if isinstance(seq, int) and not isinstance(seq, bool) and seq >= 0 else None


def segment_gaps_of(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The gaps between a recording's segments, with the messages lost per key (JSON-ready)."""
    from supcov.mcap_io import FileOrderReader
    from supcov.mcap_io.segments import recording_segments, segment_gaps

    segments = recording_segments(path)
    gaps = segment_gaps(segments, lambda p: FileOrderReader(p, lambda _k: True, segments=False), payload_seq)
    return [g.as_dict() for g in gaps]


def format_gaps(gaps: list[dict[str, Any]], keys: Keys | None, top: int = 8) -> list[str]:
    """One line per gap between segments, then its most hurt keys (relative to the run's prefix)."""
    lines = []
    prefix = f"{keys.root}/{keys.run}/" if keys is not None else ""
    for g in gaps:
        dur = "?" if g["duration_s"] is None else f"{g['duration_s']:.3f} s"
        lost = g["lost"]
        lines.append(_row("Gap", f"{g['before']} -> {g['after']}: recorder down {dur}, {lost} messages lost on "
                                 f"{len(g['keys'])} keys (by sequence numbers)"
                                 + (f", {g['unknown_keys']} keys without sequence numbers" if g["unknown_keys"]
                                    else "")))
        for n, (k, v) in enumerate(g["keys"].items()):
            if n == top:
                lines.append(f"  ... {len(g['keys']) - top} more keys (supcov info --json lists all)")
                break
            name = k[len(prefix):] if prefix and k.startswith(prefix) else k
            before = "none" if v["last_seq"] is None else v["last_seq"]
            lines.append(f"  {name}: {v['lost']} lost (last seq before {before}, first after {v['first_seq']})")
    return lines


def _row(label: str, value: object) -> str:
    return f"{label + ':':<19}{value}"


def format_run_info(info: Mapping[str, Any]) -> list[str]:
    """The readable lines about the run, the recorder and any rewrite of the file."""
    meta, run = info.get("metadata") or {}, info["run"]
    lines: list[str] = []
    if not meta.get("supcov"):
        lines.append(_row("Run", "no supcov run metadata (not a supcov recording?)"))
    else:
        parts = [f"scenario {run['scenario']}", run.get("mode") or "mode ?"]
        parts += [f"{k} {run[k]}" for k in ("seed", "strategy", "planner") if run.get(k)]
        if run.get("mode") == "realtime" and run.get("speed"):
            parts.append(f"speed {run['speed']}×")
        lines.append(_row("Run", f"{run.get('run_id') or '?'} ({', '.join(parts)})"))
        if run["versions"]:
            lines.append(_row("Versions", ", ".join(f"{k} {v}" for k, v in run["versions"].items())))
        if run.get("platform"):
            lines.append(_row("Platform", run["platform"]))
    sc = run.get("scenario_info")
    if sc and "error" in sc:
        lines.append(_row("Scenario", f"metadata TOML does not parse: {sc['error']}"))
    elif sc:
        teams = ", ".join(f"{k}: {v}" for k, v in sc["teams"].items())
        lines.append(_row("Scenario", f"{sc['name']}: {sc['agents']} agents in {len(sc['teams'])} team(s) ({teams}), "
                                      f"{sc['domain_m'][0]:g} m × {sc['domain_m'][1]:g} m, cell {sc['cell_m']:g} m, "
                                      f"dt {sc['dt_s']:g} s, t_max {sc['t_max_s']:g} s, goal {sc['goal']:g} "
                                      f"(digest {sc['digest']})"))
    rec = meta.get("recorder")
    if rec:
        lines.append(_row("Recorder", f"{rec.get('messages_written', '?')} messages written, "
                                      f"{rec.get('dropped', '?')} dropped, {rec.get('compression', '?')} chunks, "
                                      f"flush every {rec.get('flush_interval_s', '?')} s"))
    elif not info["finished"]:
        lines.append(_row("Recorder", "no final report (finish() never ran)"))
    rcv = meta.get("recovery")
    if rcv:
        was = "finished" if rcv.get("source_finished") == "true" else "unfinished"
        lines.append(_row("Recovered", f"from {rcv.get('source', '?')} ({was}): {rcv.get('messages', '?')} messages, "
                                       f"{rcv.get('truncated_bytes', '?')} B torn tail, "
                                       f"{rcv.get('corrupt_chunks', '?')} corrupt chunks"))
    exp = meta.get("export")
    if exp:
        lines.append(_row("Exported", f"{exp.get('format', '?')} export of {exp.get('source', '?')} "
                                      f"(scenes {exp.get('scene_rate_hz', '?')} Hz, grid {exp.get('grid_rate_hz', '?')} "
                                      f"Hz, frame {exp.get('frame', '?')})"))
    sig = info.get("signature")
    if sig:
        lines.append(_row("Signature", f"{sig['status']}: {sig['message']}"))
    if info.get("gaps") is not None:
        lines += format_gaps(info["gaps"], _keys_of(meta))
    kinds = info.get("kinds") or {}
    if kinds and set(kinds) != {"other"}:
        width = max(len(k) for k in kinds)
        lines.append("Message kinds:")
        for k, v in kinds.items():
            rate = "-" if v["rate_hz"] is None else f"{v['rate_hz']:.2f} Hz"
            lines.append(f"  Kind: {k:<{width}} | Keys: {v['keys']:>4} | Count: {v['count']:>8} | Rate: {rate:>11}")
    return lines


def format_full_info(info: Mapping[str, Any]) -> str:
    """The ``ros2 bag info``-like table of :func:`format_info`, with the run section before the topics and only
    the metadata records not already shown."""
    from supcov.mcap_io import format_info

    meta = info.get("metadata") or {}
    others = {k: v for k, v in meta.items() if k not in _KNOWN_RECORDS}
    base = format_info({**info, "metadata": others}).splitlines()
    at = next((i for i, ln in enumerate(base) if ln.startswith(("Topic information:", "Metadata:"))), len(base))
    extra = format_run_info(info)
    if not info["finished"]:
        extra.insert(0, " " * 19 + f"-> rewrite it as a finished file: supcov recover {info['path']} -o OUT")
    return "\n".join(base[:at] + extra + base[at:])


def signature_info(path: str | os.PathLike[str], ca: str | None) -> dict[str, Any]:
    """``{"status", "message", "segments": [{"file", ...Verdict}]}``: the recording's signature (supcov.security.signing)."""
    from supcov.security.signing import verify_segments, worst

    verdicts = verify_segments(path, ca)
    status, message = worst(verdicts)
    return {"status": status, "message": message,
            "segments": [{"file": str(seg), **v.as_dict()} for seg, v in verdicts]}


BAD_SIGNATURES = ("tampered", "untrusted", "malformed")


def source_signature(ns: argparse.Namespace, src: Path) -> dict[str, Any]:
    """The signature of what ``recover``/``export`` read, checked before they write anything.

    Their output is a new, unsigned file: from a tampered, untrusted or malformed source it would be
    a clean-looking copy of a forgery, so they refuse one (exit 1) unless ``--ignore-signature``.
    """
    try:
        sig = signature_info(src, ns.ca)
    except ValueError as exc:   # an unreadable --ca
        raise CommandError(str(exc)) from None
    if sig["status"] in BAD_SIGNATURES and not ns.ignore_signature:
        raise CommandError(f"{src}: the recording's signature is {sig['status']}: {sig['message']}; refusing to "
                           "write an unsigned copy of it (--ignore-signature to write it anyway)", status=1)
    return sig


def print_unsigned_output(sig: dict[str, Any], dst: Path) -> None:
    """Say what the source's signature was and that the output has none."""
    print(f"  source signature: {sig['status']}: {sig['message']}")
    print(f"  {dst} is not signed (only a --secure run's recorder signs, and only the files it writes): "
          "keep the source and its .sig to prove what was recorded")


def cmd_info(ns: argparse.Namespace) -> int:
    info = _guard(lambda: info_dict(ns.file), ns.file)
    try:
        sig = signature_info(ns.file, ns.ca)
    except ValueError as exc:   # an unreadable --ca
        print(f"supcov info: {exc}", file=sys.stderr)
        return 2
    info["signature"] = sig
    if ns.json:
        print(json.dumps(info, indent=2, ensure_ascii=False))
    else:
        text = format_full_info(info)
        print(text)
    if sig["status"] in ("tampered", "untrusted", "malformed"):
        print(f"supcov info: NOT AUTHENTIC: {sig['message']}", file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------------
# recover

def _human(n: int) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} B"


def _check_output(src: Path, dst: Path, force: bool) -> None:
    from supcov.mcap_io.segments import is_segment_name, recording_segments

    if dst.is_dir():
        raise CommandError(f"{dst}: is a directory; give the output file name")
    segments = _guard(lambda: recording_segments(src), src)
    if dst.exists() and any(s.exists() and os.path.samefile(s, dst) for s in segments):
        raise CommandError(f"{dst}: is the input file; write to another file")
    if is_segment_name(segments[0], dst):
        raise CommandError(f"{dst}: is named as a later segment of {segments[0]}, so it would be read as part of "
                           "that recording; write to another name")
    if dst.exists() and not force:
        raise CommandError(f"{dst}: already exists (pass --force to overwrite it)")
    if not dst.parent.is_dir():
        raise CommandError(f"{dst}: folder {dst.parent} does not exist")


def _check_input(src: Path) -> None:
    """An existing MCAP recording (finished or not, one file or segments, or a run folder), checked before
    anything is written."""
    from supcov.mcap_io import is_finished, read_metadata
    from supcov.mcap_io.segments import recording_segments

    if not src.exists():
        raise CommandError(f"{src}: no such file")
    segments = _guard(lambda: recording_segments(src), src)
    for seg in segments:
        _guard(lambda: is_finished(seg), seg)  # reads the magic and header: a non-MCAP file fails here
    if len(segments) > 1:
        _guard(lambda: read_metadata(src), src)  # segments of another run beside it fail here, named


def _guard(fn, path: str | os.PathLike[str], *, writing: bool = False):
    """Run ``fn`` turning the expected failures into :class:`CommandError` (one line, the file named)."""
    from mcap.exceptions import McapError

    from supcov.mcap_io import McapFormatError
    from supcov.mcap_io.segments import NOT_A_RUN_FOLDER

    try:
        return fn()
    except CommandError:
        raise
    except FileNotFoundError as exc:
        raise CommandError(f"{exc.filename or path}: no such file or folder") from None
    except IsADirectoryError as exc:
        what = exc.strerror if exc.strerror == NOT_A_RUN_FOLDER else "is a directory"
        raise CommandError(f"{exc.filename or path}: {what}") from None
    except PermissionError as exc:
        raise CommandError(f"{exc.filename or path}: permission denied") from None
    except McapFormatError as exc:
        raise CommandError(str(exc)) from None
    except McapError as exc:
        raise CommandError(f"{path}: unreadable MCAP file ({exc})", status=1) from None
    except OSError as exc:
        raise CommandError(f"{exc.filename or path}: {exc.strerror or exc}", status=1 if writing else 2) from None


def cmd_recover(ns: argparse.Namespace) -> int:
    from supcov.mcap_io import recover

    src, dst = Path(ns.file), Path(_output(ns))
    _check_input(src)
    _check_output(src, dst, ns.force)
    sig = source_signature(ns, src)
    st = _guard(lambda: recover(src, dst, compression=ns.compression, overwrite=ns.force), src, writing=True)
    from supcov.mcap_io.segments import recording_segments

    segments = recording_segments(src)
    state = "already finished (faithful copy)" if st.src_finished else "unfinished"
    if len(segments) > 1:
        state = f"{len(segments)} segments joined, {'all finished' if st.src_finished else 'not all finished'}"
    detail = [f"{st.chunks_read} complete chunks read"]
    if st.truncated_bytes:
        detail.append(f"{st.truncated_bytes} B torn tail ignored")
    for n, what in ((st.corrupt_chunks, "corrupt chunks skipped"), (st.corrupt_records, "corrupt records skipped"),
                    (st.orphan_messages, "messages without channel lost")):
        if n:
            detail.append(f"{n} {what}")
    print(f"recovered {st.messages} messages on {st.channels} channels ({st.metadata} metadata records, "
          f"{st.attachments} attachments) from {src} [{state}: {', '.join(detail)}]")
    if len(segments) > 1:
        for g in segment_gaps_of(src):
            dur = "?" if g["duration_s"] is None else f"{g['duration_s']:.3f} s"
            print(f"  gap {g['before']} -> {g['after']}: recorder down {dur}, {g['lost']} messages lost "
                  f"(not in any segment; `supcov info {src}` lists them per key)")
    print(f"wrote {dst} ({_human(st.dst_bytes)}, finished)")
    print_unsigned_output(sig, dst)
    return 0


# ---------------------------------------------------------------------------
# export

def cmd_export(ns: argparse.Namespace) -> int:
    from supcov.analysis.foxglove import export_foxglove

    src, dst = Path(ns.file), Path(_output(ns))
    _check_input(src)
    _check_output(src, dst, ns.force)
    for name in ("rate", "grid_rate"):
        v = getattr(ns, name)
        if not v >= 0:  # also NaN
            raise CommandError(f"--{name.replace('_', '-')} must be ≥ 0 Hz, got {v}")
    sig = source_signature(ns, src)

    def run():
        try:
            return export_foxglove(src, dst, scene_rate_hz=ns.rate, grid_rate_hz=ns.grid_rate, disks=not ns.no_disks,
                                   overwrite=ns.force)
        except ValueError as exc:  # not a supcov recording, bad scenario in the metadata
            raise CommandError(str(exc)) from None

    st = _guard(run, src, writing=True)
    teams = sorted({t.split("/")[2] for t in st.topics if t.startswith("/status/")})
    print(f"exported {src} -> {dst}: {st.ticks} ticks ({st.t_start:g}–{st.t_end:g} s simulated), "
          f"{st.messages} messages on {len(st.topics)} topics, {_human(st.dst_bytes)}, in {st.wall_s:.1f} s")
    if st.undecodable:
        print(f"  skipped {st.undecodable} undecodable messages of {st.src_messages}")
    print("  Foxglove 3D panel: /scene/domain, /scene/agents, /scene/supervisors, /coverage (colour by field q), "
          "frame world")
    if teams:
        print(f"  Plot panel: /status/{teams[0]}.covered_fraction, /status/{teams[0]}.e, "
              f"/agent/{teams[0]}/0.gamma, ...")
    print_unsigned_output(sig, dst)
    return 0


# ---------------------------------------------------------------------------
# argparse

def _output(ns: argparse.Namespace) -> str:
    """``-o FILE``, or the old positional OUT (with a deprecation line); CommandError if neither or both."""
    from supcov.flags import output_from

    try:
        return output_from(ns, f"supcov {ns.command}")
    except SystemExit as exc:
        raise CommandError(str(exc.code).removeprefix(f"supcov {ns.command}: ")) from None


def _wrap(fn):
    """Sub-command entry: a CommandError becomes one line on stderr and its exit status."""

    def run(ns: argparse.Namespace) -> int:
        try:
            return fn(ns)
        except CommandError as exc:
            print(f"supcov {ns.command}: {exc}", file=sys.stderr)
            return exc.status

    return run


def _rate(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number ≥ 0, got {text}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``info``, ``recover`` and ``export`` to the ``supcov`` sub-parsers."""
    p = sub.add_parser("info", help="summarise a recording (like `ros2 bag info`)",
                       description="Summarise an MCAP recording: size, compression, start, end and duration, "
                       "messages and rates per key and per message kind, the run's metadata (scenario, versions, "
                       "seed, mode, strategy), and whether the file was finished cleanly or is read by linear scan "
                       "(recorder killed), and its signature: a --secure run's recorder signs each file it finishes "
                       "(FILE.sig); valid, tampered (the file changed after it was signed), untrusted (not the run's "
                       "recorder, or another CA), malformed, unverified (no CA), missing (a secure run's file without "
                       "one) or unsigned. Exit status 1 for tampered, untrusted or malformed. Works on unfinished files.")
    p.add_argument("file", help="MCAP file or run folder (its later segments run.seg1.mcap, ... (written by a recorder restarted with --continue) are read with it, in order, as one recording; a run folder means its run.mcap; the gaps between segments are listed with the "
                   "messages lost per key, by their sequence numbers)")
    p.add_argument("--json", action="store_true", help="print everything as one JSON object")
    p.add_argument("--ca", metavar="FILE", default=None,
                   help="CA certificate to check the recorder's signature against (default: certs/ca.pem in the "
                   "recording's folder, which whoever can rewrite the file can replace too: compare fingerprints)")
    p.set_defaults(func=_wrap(cmd_info), command="info")

    p = sub.add_parser("recover", help="rewrite an unfinished recording as a finished MCAP file",
                       description="Rewrite an MCAP file whose recorder was killed (no summary, no footer, maybe a "
                       "torn chunk at the end) as a finished file: every complete chunk's messages, channels and "
                       "metadata, plus a 'recovery' metadata record. A finished input is copied faithfully. The source's "
                       "signature (a --secure run's) is checked first and printed; the output is not signed.")
    p.add_argument("file", help="MCAP file to recover, or a run folder (its run.mcap); later segments (run.seg1.mcap, "
                   "..., from a recorder restarted with --continue) are read with it, and the output is one finished "
                   "file holding them all")
    add_output_file(p, required=True, help="the finished MCAP file to write", legacy_out=False)
    add_legacy_positional_output(p)
    p.add_argument("--force", action="store_true", help="overwrite the output file if it exists")
    p.add_argument("--compression", choices=["zstd", "lz4", "none"], default=None,
                   help="chunk compression of the output (default: the input's)")
    p.set_defaults(func=_wrap(cmd_recover), command="recover")
    rec_p = p

    p = sub.add_parser("export", help="export a recording for Foxglove",
                       description="Write a second MCAP file for Foxglove: JSON channels with Foxglove's schemas "
                       "(robots and supervisors as foxglove.SceneUpdate, coverage Q as foxglove.Grid rebuilt from "
                       "the recorded poses, poses, transforms, and team and agent status for the Plot panel), so "
                       "the run opens in Foxglove with no extension. The source's signature (a --secure run's) is "
                       "checked first and printed; the output is not signed.")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--foxglove", dest="format", action="store_const", const="foxglove", default="foxglove",
                     help="Foxglove: JSON-encoded channels with Foxglove's JSON schemas (the default and only "
                     "format; accepted for scripts that name it)")
    p.add_argument("file", help="supcov MCAP recording (finished or not) or a run folder (its run.mcap); later "
                   "segments are read with it as one recording")
    add_output_file(p, required=True, help="the MCAP file to write", legacy_out=False)
    add_legacy_positional_output(p)
    p.add_argument("--rate", type=_rate, default=10.0,
                   help="scene, pose and agent-status messages per simulated second (0 = every tick; default 10)")
    p.add_argument("--grid-rate", type=_rate, default=2.0,
                   help="coverage grids per simulated second (0 = every tick; default 2)")
    p.add_argument("--no-disks", action="store_true", help="do not draw the sensing disks")
    p.add_argument("--force", action="store_true", help="overwrite the output file if it exists")
    p.set_defaults(func=_wrap(cmd_export), command="export")
    exp_p = p

    for p in (rec_p, exp_p):
        p.add_argument("--ca", metavar="FILE", default=None,
                       help="CA certificate to check the source's signature against (default: certs/ca.pem in its "
                       "folder); a tampered, untrusted or malformed source is refused (exit 1)")
        p.add_argument("--ignore-signature", action="store_true",
                       help="write the output even from a source whose signature is tampered, untrusted or malformed")

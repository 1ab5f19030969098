"""The metadata records of a supcov recording: what the file says about its run.

MCAP metadata is strictly ``str -> str``; :func:`run_metadata` builds the standard
records, :func:`check_metadata` refuses anything else before a file is created,
:func:`merge_metadata` folds several records of one name (later keys win).
"""

from __future__ import annotations

import platform
from collections.abc import Mapping
from importlib import metadata as _importlib_metadata

from mcap.records import Metadata

from supcov import __version__ as _SUPCOV_VERSION
from supcov.wire import SCHEMA_VERSION

def run_metadata(
    *,
    scenario_name: str,
    run_id: str,
    mode: str,
    seed: int | None = None,
    scenario_toml: str | None = None,
    extra: Mapping[str, str] | None = None,
) -> dict[str, dict[str, str]]:
    """Build the standard metadata records for a run, so the file describes itself.

    Returns ``{"supcov": {scenario, run_id, mode, seed, versions...}}`` plus
    ``{"scenario": {"toml": full text}}`` when ``scenario_toml`` is given.
    """

    def version(dist: str) -> str:
        try:
            return _importlib_metadata.version(dist)
        except _importlib_metadata.PackageNotFoundError:
            return "not installed"

    rec = {
        "scenario": scenario_name,
        "run_id": run_id,
        "mode": mode,
        "seed": "" if seed is None else str(seed),
        "supcov_version": _SUPCOV_VERSION,
        # The payloads' schema (supcov.wire): a reader of another version refuses the file, naming both.
        "wire_schema": str(SCHEMA_VERSION),
        "zenoh_version": version("eclipse-zenoh"),
        "mcap_version": version("mcap"),
        "numpy_version": version("numpy"),
        "msgpack_version": version("msgpack"),
        "python_version": platform.python_version(),
        "platform": platform.platform(),
    }
    if extra:
        rec.update({str(k): str(v) for k, v in extra.items()})
    out = {"supcov": rec}
    if scenario_toml is not None:
        out["scenario"] = {"toml": scenario_toml}
    return out


def check_wire_schema(path: object, meta: dict[str, dict[str, str]]) -> None:
    """Refuse, with one ValueError naming both versions, a recording whose payloads this codec cannot read.

    A recording names its schema in its metadata (``wire_schema``); recordings made before the field
    existed are of schema 1.  Without the check such a file would load as nothing but undecodable messages.
    """
    if "supcov" not in meta:
        return  # not a supcov recording at all: the caller says so
    got = meta["supcov"].get("wire_schema", "1")
    if got != str(SCHEMA_VERSION):
        raise ValueError(f"{path}: recorded with wire schema version {got}, but this supcov reads version "
                         f"{SCHEMA_VERSION} only; read it with the supcov that recorded it "
                         f"(supcov_version {meta['supcov'].get('supcov_version', 'unknown')})")


def check_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, str]]:
    # MCAP metadata is strictly str -> str; reject anything else up front, naming the field,
    # rather than failing inside the writer thread after the file was created.
    out: dict[str, dict[str, str]] = {}
    for name, rec in metadata.items():
        if not isinstance(name, str):
            raise TypeError(f"metadata record name must be str, got {type(name).__name__}: {name!r}")
        if not isinstance(rec, Mapping):
            raise TypeError(f"metadata[{name!r}] must be a mapping of str to str, got {type(rec).__name__}")
        for k, v in rec.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise TypeError(
                    f"metadata[{name!r}][{k!r}] must be str -> str, got {type(k).__name__} -> {type(v).__name__}")
        out[name] = dict(rec)
    return out



def merge_metadata(out: dict[str, dict[str, str]], m: Metadata) -> None:
    # Several records with one name are merged in file order (later keys win).
    out.setdefault(m.name, {}).update(m.metadata)

"""Run folders: where a run's summary, figures and recording go."""

from __future__ import annotations

import json
import time
from pathlib import Path


def make_run_dir(out: str | None, scenario: str, strategy: str, seed: int, root: str = "runs") -> Path:
    """``out`` if given, else ``runs/<scenario>-<strategy>-s<seed>-<UTC timestamp>``; created if missing."""
    path = Path(out) if out else Path(root) / f"{scenario}-{strategy}-s{seed}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f"supcov: cannot create run folder {path}: {exc.strerror}") from None
    return path


def write_summary(run_dir: Path, summary: dict) -> Path:
    path = run_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return path

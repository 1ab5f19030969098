"""Output paths checked before the work that fills them starts."""

from __future__ import annotations

from pathlib import Path


def check_writable(path: str | Path) -> str | None:
    """Why the file ``path`` cannot be written (one line), or None; leaves no file behind.

    Checked before a run or a benchmark starts, so an unwritable output fails at once rather
    than after the work (or, for the recorder, after waiting for the router and the others).
    """
    path = Path(path)
    existed = path.exists()
    try:
        with open(path, "ab"):  # "a": an existing file is kept as it is until it is replaced
            pass
    except OSError as exc:
        return f"cannot write {path}: {exc.strerror or exc}"
    if not existed:
        path.unlink(missing_ok=True)
    return None

"""Private keys that never touch the disk: one sealed memory file per identity, inherited by its process.

``supcov run --secure`` makes the run's certificates and keeps each private key in an anonymous
memory file (``memfd_create``), sealed read-only.  A child gets only its own key's descriptor
(``pass_fds``) and reads it through ``/proc/self/fd/N``: Zenoh's TLS reads a key *file* (the path
can be opened again whenever a link is made, so the file must stay as long as the process lives),
and the recorder reads it once more to sign the recording.  Nothing is written to the run folder,
so whoever can read that folder, during the run or after a SIGKILLed launcher, finds no key; the
memory files vanish with the last process holding them.  Processes of the same user can still
open another process's descriptors through ``/proc/<pid>/fd`` (as they can read its memory):
the boundary is the user account, not the run folder.

Where ``memfd_create`` is missing (not Linux) the keys go to ``<certs>/<name>.key`` (0600) as
before, and the launcher deletes them when the run is over.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from supcov.security.certs import paths


class KeyFds:
    """The private keys of one run, name → an inheritable descriptor (or a 0600 file, see the module)."""

    def __init__(self, keys: dict[str, bytes], fallback_dir: Path):
        self._fds: dict[str, int] = {}
        self._files: dict[str, Path] = {}
        memfd = getattr(os, "memfd_create", None)
        for name, pem in keys.items():
            if memfd is None:
                p = paths(fallback_dir, name).key
                fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                with os.fdopen(fd, "wb") as fh:
                    fh.write(pem)
                self._files[name] = p
                continue
            fd = memfd(f"supcov-key-{name}", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
            os.write(fd, pem)
            # Read-only from now on, for every holder of the descriptor (a child cannot alter its key).
            fcntl.fcntl(fd, fcntl.F_ADD_SEALS,
                        fcntl.F_SEAL_WRITE | fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_SEAL)
            self._fds[name] = fd

    @property
    def in_memory(self) -> bool:
        return not self._files

    def path(self, name: str) -> str:
        """Where ``name``'s key is read, in this process and in a child given :meth:`pass_fds` (same number)."""
        if name in self._files:
            return str(self._files[name])
        return f"/proc/self/fd/{self._fds[name]}"

    def pass_fds(self, name: str) -> tuple[int, ...]:
        """The descriptors a child with identity ``name`` must inherit (none for file keys)."""
        return (self._fds[name],) if name in self._fds else ()

    def close(self) -> None:
        """Close every descriptor (children keep their own copies until they exit); delete file keys."""
        for fd in self._fds.values():
            os.close(fd)
        self._fds.clear()
        for p in self._files.values():
            try:
                p.unlink()
            except FileNotFoundError:
                pass
        self._files.clear()

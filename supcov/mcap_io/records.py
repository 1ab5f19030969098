"""The MCAP byte layout supcov relies on, and the record it hands out.

Constants of the format (magic, record framing, footer size, limits), the chunk
compressions the writer offers, :class:`Record` (one recorded message), the
error for a file that is not MCAP at all, and the low-level checks every reader
starts with: open with a clear error, is the file finished (footer and closing
magic present), decompress and CRC-check one chunk.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType

from supcov import __version__ as _SUPCOV_VERSION

MESSAGE_ENCODING = "msgpack"
LIBRARY = f"supcov/{_SUPCOV_VERSION}; {LIBRARY_IDENTIFIER}"

_MAGIC = b"\x89MCAP0\r\n"
_FRAME = struct.Struct("<BQ")          # record opcode (u8) + body length (u64)
_FOOTER_BODY_LEN = 8 + 8 + 4           # summary_start, summary_offset_start, summary_crc
_MAX_CHANNELS = 0xFFFF                  # channel ids are u16 in MCAP
_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF

_COMPRESSION = {
    "zstd": (CompressionType.ZSTD, "zstandard"),
    "lz4": (CompressionType.LZ4, "lz4"),
    "none": (CompressionType.NONE, None),
}


class McapFormatError(McapError):
    """The file is not MCAP at all (empty, wrong magic, no header)."""


# --------------------------------------------------------------------------------------------
# Records and metadata
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Record:
    """One recorded message.

    ``sequence`` is the MCAP message sequence (u32): the caller's, or a
    per-key counter from 0 assigned by the recorder.
    """

    key: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int



def _open_checked(path: str | os.PathLike[str]) -> tuple[BinaryIO, int]:
    fh = open(path, "rb")  # FileNotFoundError etc. name the path themselves
    try:
        size = os.fstat(fh.fileno()).st_size
        head = fh.read(len(_MAGIC) + _FRAME.size)
        if size == 0:
            raise McapFormatError(f"{os.fspath(path)}: empty file, not an MCAP file")
        if head[: len(_MAGIC)] != _MAGIC:
            raise McapFormatError(f"{os.fspath(path)}: not an MCAP file (bad magic {head[:8]!r})")
        if len(head) < len(_MAGIC) + _FRAME.size or head[len(_MAGIC)] != Opcode.HEADER:
            raise McapFormatError(f"{os.fspath(path)}: MCAP magic but no header record")
    except BaseException:
        fh.close()
        raise
    return fh, size


def _tail_is_footer(fh: BinaryIO, size: int) -> bool:
    n = _FRAME.size + _FOOTER_BODY_LEN + len(_MAGIC)
    if size < len(_MAGIC) + _FRAME.size + n:
        return False
    fh.seek(size - n)
    tail = fh.read(n)
    opcode, length = _FRAME.unpack_from(tail)
    return opcode == Opcode.FOOTER and length == _FOOTER_BODY_LEN and tail[-len(_MAGIC):] == _MAGIC


def is_finished(path: str | os.PathLike[str]) -> bool:
    """True if the file was finished cleanly (summary, footer and closing magic present)."""
    fh, size = _open_checked(path)
    with fh:
        return _tail_is_footer(fh, size)



def _decompress(chunk: Chunk) -> bytes:
    """A chunk's records, CRC-checked (a corrupt chunk raises McapError, as reading a finished file must)."""
    where = f"chunk starting at log time {chunk.message_start_time} ns"
    try:
        if chunk.compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = bytes(chunk.data)
        else:
            raise McapError(f"{where}: unsupported compression {chunk.compression!r}")
    except McapError:
        raise
    except Exception as exc:  # noqa: BLE001 - the codecs' own errors on corrupt data
        raise McapError(f"{where}: cannot decompress ({type(exc).__name__}: {exc})") from None
    if len(data) != chunk.uncompressed_size or (chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc):
        raise McapError(f"{where}: size or CRC mismatch (corrupt file)")
    return data

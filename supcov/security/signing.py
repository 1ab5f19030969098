"""A secure run's recording, signed by its recorder; the check that ``supcov info`` and ``report`` make of it.

Without a signature anyone who can write a recording can rewrite it into a consistent one (any MCAP
writer recomputes the chunk CRCs), and every after-the-run verdict is then the rewritten run's.  In
a ``--secure`` run the recorder holds a certificate of the run's own CA (common name ``recorder``);
when it has finished a file it signs the file's SHA-256 with that certificate's key (ECDSA P-256)
and writes a sidecar ``<file>.sig`` (JSON: digest, size, the certificate, the signature).  The
recorder's key never reaches the run folder (``supcov run --secure`` hands it over in memory,
:mod:`supcov.security.keyfds`) and the CA's key was never kept, so whoever can rewrite the file
cannot sign it as this run's recorder, during the run or after it.

Verifying needs a CA to trust: ``--ca FILE``, or else ``certs/ca.pem`` in the recording's run folder
(which whoever can rewrite the file may replace as well: compare its fingerprint, printed by
``supcov run --secure`` and here, with one kept elsewhere).  Verdicts (:class:`Verdict`):

* ``valid`` — the file is byte for byte what the run's recorder signed;
* ``tampered`` — the file's digest or size differs from the signed one, or the signature does not verify;
* ``untrusted`` — the signing certificate is not the recorder's, or not issued by the trusted CA;
* ``malformed`` — the sidecar is not a signature file;
* ``unverified`` — a signature that matches its own certificate, but no CA to check that certificate against;
* ``missing`` — no sidecar, in a folder holding a secure run's CA (the recorder was killed before it
  finished the file, or the signature was removed);
* ``unsigned`` — no sidecar and no CA: a plain run's recording.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from supcov.security.certs import read_pem_file

FORMAT = "supcov-recording-signature/1"
SIGNER = "recorder"
# What the signature covers: a fixed context (a signature over a bare digest could be replayed as some
# other protocol's) and the file's SHA-256.
_CONTEXT = b"supcov recording signature 1\x00"
MAX_SIDECAR_BYTES = 64 * 1024   # a genuine sidecar is about 1.5 KiB
BAD = ("tampered", "untrusted", "malformed")   # verdicts that make info and report exit 1


def signature_path(recording: str | os.PathLike) -> Path:
    """Where the signature of ``recording`` is: the same path with ``.sig`` appended."""
    return Path(str(recording) + ".sig")


def default_ca(recording: str | os.PathLike) -> Path:
    """The CA certificate of the run folder a recording is in (``<folder>/certs/ca.pem``)."""
    return Path(recording).parent / "certs" / "ca.pem"


def file_digest(path: str | os.PathLike) -> tuple[str, int]:
    """(SHA-256 hex, size in bytes) of a file, read in 1 MiB blocks."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            size += len(block)
    return h.hexdigest(), size


def sign_recording(recording: str | os.PathLike, cert_path: str | os.PathLike,
                   key_path: str | os.PathLike) -> Path:
    """Sign a finished recording with a certificate's key; returns the sidecar written (atomically)."""
    digest, size = file_digest(recording)
    key = serialization.load_pem_private_key(read_pem_file(key_path), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{key_path}: not an EC private key")
    cert_pem = read_pem_file(cert_path)
    signature = key.sign(_CONTEXT + bytes.fromhex(digest), ec.ECDSA(hashes.SHA256()))
    doc = {"format": FORMAT, "file": Path(recording).name, "sha256": digest, "size": size,
           "certificate": cert_pem.decode("ascii"), "signature": base64.b64encode(signature).decode("ascii")}
    out = signature_path(recording)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out)
    return out


@dataclass(frozen=True)
class Verdict:
    status: str                  # see the module docstring
    message: str                 # one line, for people
    signer: str | None = None    # the signing certificate's common name
    ca_fingerprint: str | None = None   # SHA-256 of the trusted CA certificate (DER), hex

    @property
    def bad(self) -> bool:
        return self.status in BAD

    def as_dict(self) -> dict:
        return {"status": self.status, "message": self.message, "signer": self.signer,
                "ca_fingerprint": self.ca_fingerprint}


def fingerprint(cert: x509.Certificate) -> str:
    """SHA-256 of a certificate's DER encoding, hex, in colon-free lower case."""
    return cert.fingerprint(hashes.SHA256()).hex()


def _load_ca(ca: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(read_pem_file(ca))
    except (OSError, ValueError) as exc:
        raise ValueError(f"CA certificate {ca} cannot be read: {exc}") from None


def verify_recording(recording: str | os.PathLike, ca: str | os.PathLike | None = None) -> Verdict:
    """Check ``recording`` against its sidecar and the CA (``ca``, else :func:`default_ca`).

    Raises ValueError only when an explicitly given ``ca`` cannot be read.
    """
    recording = Path(recording)
    sig_path = signature_path(recording)
    ca_path = Path(ca) if ca is not None else default_ca(recording)
    ca_cert = _load_ca(ca_path) if ca is not None or ca_path.is_file() else None
    ca_fp = fingerprint(ca_cert) if ca_cert is not None else None
    if not sig_path.exists():
        if ca_cert is not None:
            return Verdict("missing", f"no signature ({sig_path.name} is missing), though {ca_path} is a secure "
                           "run's CA: the recorder did not finish the file, or its signature was removed",
                           ca_fingerprint=ca_fp)
        return Verdict("unsigned", "not signed (a run without --secure)")
    try:
        if not sig_path.is_file():   # a FIFO would block the read for ever
            raise ValueError("not a regular file")
        if sig_path.stat().st_size > MAX_SIDECAR_BYTES:
            raise ValueError(f"larger than {MAX_SIDECAR_BYTES} bytes")
        doc = json.loads(sig_path.read_text(encoding="utf-8"))
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} document")
        want_digest, want_size = doc["sha256"], doc["size"]
        if not (isinstance(want_digest, str) and len(want_digest) == 64 and isinstance(want_size, int)):
            raise ValueError("no sha256/size")
        cert = x509.load_pem_x509_certificate(str(doc["certificate"]).encode("ascii"))
        signature = base64.b64decode(str(doc["signature"]), validate=True)
        signed = _CONTEXT + bytes.fromhex(want_digest)
    except (OSError, UnicodeError, KeyError, TypeError, ValueError, binascii.Error, RecursionError) as exc:
        return Verdict("malformed", f"{sig_path} is not a signature file: {exc}", ca_fingerprint=ca_fp)
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    signer = str(names[0].value) if names else None
    public = cert.public_key()
    if not isinstance(public, ec.EllipticCurvePublicKey):
        return Verdict("untrusted", "signed with a certificate that has no EC key", signer, ca_fp)
    try:
        public.verify(signature, signed, ec.ECDSA(hashes.SHA256()))
    except InvalidSignature:
        return Verdict("tampered", f"the signature in {sig_path.name} does not verify with its certificate",
                       signer, ca_fp)
    digest, size = file_digest(recording)
    if (digest, size) != (want_digest, want_size):
        return Verdict("tampered", f"the file changed after {signer or '?'} signed it: {size} bytes, SHA-256 "
                       f"{digest[:16]}…, signed {want_size} bytes, {want_digest[:16]}…", signer, ca_fp)
    if ca_cert is None:
        return Verdict("unverified", f"signed by a certificate named {signer!r}, but there is no CA to check it "
                       f"against ({ca_path} is missing; give --ca)", signer)
    try:
        cert.verify_directly_issued_by(ca_cert)
    except (ValueError, TypeError, InvalidSignature):
        return Verdict("untrusted", f"signed by {signer!r}, whose certificate the CA {ca_path} did not issue "
                       f"(CA fingerprint {ca_fp[:16]}…)", signer, ca_fp)
    if signer != SIGNER:
        return Verdict("untrusted", f"signed by {signer!r}, not by the run's recorder", signer, ca_fp)
    return Verdict("valid", f"signed by the run's recorder (CA {ca_path}, SHA-256 fingerprint {ca_fp})", signer, ca_fp)


def verify_segments(path: str | os.PathLike, ca: str | os.PathLike | None = None) -> list[tuple[Path, Verdict]]:
    """:func:`verify_recording` of every segment of a recording (or run folder), in order."""
    from supcov.mcap_io.segments import recording_segments

    return [(seg, verify_recording(seg, ca)) for seg in recording_segments(path)]


_ORDER = ("malformed", "untrusted", "tampered", "missing", "unverified", "unsigned", "valid")


def worst(verdicts: list[tuple[Path, Verdict]]) -> tuple[str, str]:
    """(status, one line) of a recording's segments: the worst verdict, naming its file when there are several."""
    if not verdicts:
        return "unsigned", "no recording"
    seg, v = min(verdicts, key=lambda sv: _ORDER.index(sv[1].status))
    if len(verdicts) == 1:
        return v.status, v.message
    same = sum(1 for _, w in verdicts if w.status == v.status)
    return v.status, f"{seg.name} ({same} of {len(verdicts)} segments {v.status}): {v.message}"

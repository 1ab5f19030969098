"""Identities (X.509 certificates) and the least-privilege Zenoh access control of a run.

Pure code: no Zenoh, no asyncio.  ``certs`` writes a private CA and one certificate per
process; ``acl`` derives from the scenario which keys each identity may publish and read.
"""

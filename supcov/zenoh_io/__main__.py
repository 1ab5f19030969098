"""``python -m supcov.zenoh_io``: run a Zenoh router (see :mod:`supcov.zenoh_io.router`)."""

from supcov.zenoh_io.router import router_cli

router_cli()

"""supcov: supervised dynamic coverage control of multi-robot teams.

The shared package: field math and control laws (pure numpy), scenarios,
messages and their wire codec, Zenoh and MCAP helpers.  Process packages
(``agent``, ``world``, ``supervisor``) build on it; ``supcov.app`` (engine,
launcher, CLI) sits on top of them all.  Nothing else in ``supcov`` imports a
process package.
"""

__version__ = "0.1.0"

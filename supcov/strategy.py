"""How each strategy maps a mode to the coverage-law weight and the sensing intensity.

* ``supervised`` — the paper: blend weight and sensing are both γ(t) (continuous).
* ``switching`` — Hussein & Stipanović style baseline: hard switch between the
  coverage law and point tracking, sensing always on.
* ``lawnmower`` — boustrophedon lanes tracked with the coverage law off, sensing on.
"""

from __future__ import annotations

from supcov.transition import Mode, gamma

STRATEGIES = ("supervised", "switching", "lawnmower")


def weights(strategy: str, mode: Mode, t_switch: float, t: float, tau_gamma: float,
            shape: str) -> tuple[float, float]:
    """(blend weight of ū, sensing intensity) for an agent at time ``t`` (s)."""
    if strategy == "supervised":
        g = gamma(mode, t_switch, t, tau_gamma, shape)
        return g, (0.0 if mode == Mode.DONE else g)
    if mode == Mode.DONE:
        return 1.0, 0.0
    if strategy == "switching":
        return (1.0 if mode == Mode.COVERAGE else 0.0), 1.0
    if strategy == "lawnmower":
        return (1.0 if mode == Mode.COVERAGE else 0.0), 1.0
    raise ValueError(f"unknown strategy {strategy!r}; expected one of {STRATEGIES}")


def needs_potential(strategy: str, mode: Mode) -> bool:
    """Whether the supervisor uses ℓ̂ in this mode; when it does not, an agent may skip evaluating ū.

    In TRACKING the coverage law has weight 0 under ``supervised`` and ``switching``
    and the supervisor only waits for arrival, so ū and ℓ̂ would be computed for nothing.
    """
    return not (mode == Mode.TRACKING and strategy in ("supervised", "switching"))

"""Control strategies: the one registry of their names, help texts and mode → weights rules.

* ``supervised`` — the paper: blend weight and sensing are both γ(t) (continuous).
* ``switching`` — Hussein & Stipanović style baseline: hard switch between the
  coverage law and point tracking, sensing always on.
* ``lawnmower`` — boustrophedon lanes tracked with the coverage law off, sensing on.
* ``supervised-sensing`` — ours, a departure from the paper: the paper's blend weight γ(t) and
  mode machine, but the sensor stays at full intensity while tracking and in the ramps (the
  paper weights sensing by γ, so a deployment senses nothing).

Scenario validation, the CLI's ``--strategy`` choices and help and ``supcov bench coverage`` read
:data:`REGISTRY`; the mode machines (supervisor/modes.py) are keyed by the same names (a test checks
that every strategy has one).
"""

from __future__ import annotations

from dataclasses import dataclass

from supcov.transition import Mode, gamma


@dataclass(frozen=True)
class Strategy:
    name: str
    help: str           # one line for --help
    blend: bool         # True: weight and sensing follow γ(t); False: hard switch, sensing always on
    # Whether the supervisor reads ℓ̂ while the agent tracks (the lawnmower dwells on its
    # clean-up targets until ℓ̂ says nothing is left); when it does not, ū is not needed there.
    lhat_in_tracking: bool
    # Blend only: True keeps the sensor at full intensity in every mode but DONE instead of weighting
    # it by γ (not the paper's scheme: there a deployment is blind).
    sense_always: bool = False

    def weights(self, mode: Mode, t_switch: float, t: float, tau_gamma: float, shape: str) -> tuple[float, float]:
        """(blend weight of ū, sensing intensity) for an agent at time ``t`` (s)."""
        if self.blend:
            g = gamma(mode, t_switch, t, tau_gamma, shape)
            if mode == Mode.DONE:
                return g, 0.0
            return g, (1.0 if self.sense_always else g)
        if mode == Mode.DONE:
            return 1.0, 0.0
        return (1.0 if mode == Mode.COVERAGE else 0.0), 1.0

    def needs_potential(self, mode: Mode) -> bool:
        """Whether the supervisor uses ℓ̂ in this mode; when it does not, an agent may skip evaluating ū.

        In TRACKING the coverage law has weight 0 under ``supervised`` and ``switching``
        and the supervisor only waits for arrival, so ū and ℓ̂ would be computed for nothing.
        """
        return mode != Mode.TRACKING or self.lhat_in_tracking


REGISTRY: dict[str, Strategy] = {s.name: s for s in (
    Strategy("supervised", "the paper: coverage and tracking blended by γ(t), sensing weighted by γ",
             blend=True, lhat_in_tracking=False),
    Strategy("switching", "baseline: hard switch between coverage law and point tracking, sensing always on",
             blend=False, lhat_in_tracking=False),
    Strategy("lawnmower", "baseline: boustrophedon lanes, then clean-up targets, sensing always on",
             blend=False, lhat_in_tracking=True),
    Strategy("supervised-sensing", "ours, departs from the paper: supervised's γ blend, but sensing stays on "
             "while tracking", blend=True, lhat_in_tracking=False, sense_always=True),
)}
STRATEGIES: tuple[str, ...] = tuple(REGISTRY)


def get(strategy: str) -> Strategy:
    """The registered strategy of that name; ValueError naming the choices otherwise."""
    try:
        return REGISTRY[strategy]
    except KeyError:
        raise ValueError(f"unknown strategy {strategy!r}; expected one of {STRATEGIES}") from None


def describe() -> str:
    """``name: help; ...`` for --help texts."""
    return "; ".join(f"{s.name}: {s.help}" for s in REGISTRY.values())


def weights(strategy: str, mode: Mode, t_switch: float, t: float, tau_gamma: float,
            shape: str) -> tuple[float, float]:
    """(blend weight of ū, sensing intensity) for an agent at time ``t`` (s)."""
    return get(strategy).weights(mode, t_switch, t, tau_gamma, shape)


def needs_potential(strategy: str, mode: Mode) -> bool:
    """Whether the supervisor uses ℓ̂ of an agent of this strategy in this mode."""
    return get(strategy).needs_potential(mode)

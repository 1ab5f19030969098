"""Operating modes and the smooth transition signal γ_i(t) (method §1).

γ is a pure function of (mode, switch time, τ_γ, shape, t), so the agent that
applies it and the supervisor that integrates the agent's sensing evaluate it
identically without ever exchanging samples.
"""

from __future__ import annotations

from enum import IntEnum


class Mode(IntEnum):
    """Paper numbering for modes 1–4; DONE means the task is finished and agents hold."""

    COVERAGE = 1     # γ ≡ 1
    TO_TRACKING = 2  # γ falls 1 → 0
    TRACKING = 3     # γ ≡ 0
    TO_COVERAGE = 4  # γ rises 0 → 1
    DONE = 5         # task finished: u = 0


RAMP_SHAPES = ("smoothstep", "quintic")


def ramp(tau: float, shape: str = "smoothstep") -> float:
    """Monotone ramp from 0 to 1 on τ ∈ [0, 1]; clipped outside.

    ``smoothstep`` 3τ² − 2τ³ is C¹; ``quintic`` 10τ³ − 15τ⁴ + 6τ⁵ is C².
    """
    if tau <= 0.0:
        return 0.0
    if tau >= 1.0:
        return 1.0
    # Clamped: rounding near τ = 1 must not push γ out of [0, 1] or make the ramp run backwards.
    if shape == "smoothstep":
        return min(1.0, tau * tau * (3.0 - 2.0 * tau))
    if shape == "quintic":
        return min(1.0, tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)))
    raise ValueError(f"unknown ramp shape {shape!r}; expected one of {RAMP_SHAPES}")


def gamma(mode: Mode, t_switch: float, t: float, tau_gamma: float, shape: str = "smoothstep") -> float:
    """γ_i(t) for an agent that entered ``mode`` at ``t_switch`` (s); ramps last ``tau_gamma`` s."""
    if mode == Mode.COVERAGE or mode == Mode.DONE:
        return 1.0
    if mode == Mode.TRACKING:
        return 0.0
    progress = ramp((t - t_switch) / tau_gamma, shape) if tau_gamma > 0 else 1.0
    if mode == Mode.TO_TRACKING:
        return 1.0 - progress
    return progress  # TO_COVERAGE

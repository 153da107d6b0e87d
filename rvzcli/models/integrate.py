"""Fixed-step integration shared by every plant."""

from __future__ import annotations

from collections.abc import Callable

Derivative = Callable[[list[float]], list[float]]


def rk4_step(f: Derivative, state: list[float], dt: float) -> list[float]:
    """One classical Runge-Kutta step of `f` (inputs held constant over the step)."""
    k1 = f(state)
    k2 = f([s + 0.5 * dt * k for s, k in zip(state, k1, strict=True)])
    k3 = f([s + 0.5 * dt * k for s, k in zip(state, k2, strict=True)])
    k4 = f([s + dt * k for s, k in zip(state, k3, strict=True)])
    sixth = dt / 6.0
    return [
        s + sixth * (a + 2.0 * b + 2.0 * c + d)
        for s, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    ]

"""Sources and sinks: where values enter and leave the network.

Source (writes ``name``):  out(t) = value            (constant)
                           out(t) = f(t)             (function of time)
                           out(t) = host[name](t)    (host program or robot sensor)
                           out(t) = noise(seed, t/dt) (white_noise, band_limited: see nspec/noise.py)
Sink (reads ``name.in``):  the summed input of all connections into it is the
value handed to the host (outputs), the robot (actuators) or a probe.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .core import Op, op


@op
class Source(Op):
    size: int
    source: str  # "constant", "function", "host", "sensor", "white_noise" or "band_limited"
    value: np.ndarray | None = None  # constant
    function: str | None = None  # expression of t
    shape: tuple[int, ...] = ()  # image-like host values
    binding: tuple[tuple[str, Any], ...] = ()  # robot sensor: (("joint", "steer"), ("quantity", "qpos"))
    noise: tuple[tuple[str, float], ...] | None = None  # noise parameters: (("std", 0.1),) or rms, high, period
    seed: int | None = None  # noise sources: set by the seed pass

    @property
    def writes(self) -> tuple[str, ...]:
        return (self.name,)


@op
class Sink(Op):
    size: int
    sink: str  # "output", "actuator" or "probe"
    binding: tuple[tuple[str, Any], ...] = ()

    @property
    def reads(self) -> tuple[str, ...]:
        return (f"{self.name}.in",)

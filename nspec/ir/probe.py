"""Probes record a signal every step, through an optional lowpass synapse.

y <- c.y + (1 - c).g.x[index]   (c = exp(-dt/tau)), or y = g.x[index] with no synapse;
g is the probe's gain (None: 1; a spiking layer's scale_firing_rates for its spikes in Hz).
With ``sample_every = k`` the recorded data holds steps k, 2k, ... only.
Decoded ensemble outputs are probed through a decoded connection into a probe sink.
"""

from __future__ import annotations

from .core import Op, op


@op
class Probe(Op):
    target: str  # signal name
    size: int
    index: tuple[int, ...] | None = None
    synapse: float | None = None
    what: str = "output"  # output, spikes, voltage, input
    gain: float | None = None  # the recorded value is gain times the signal (None: 1; a layer's spikes: its scale)
    sample_every: int | None = None  # k steps: the data keeps steps k, 2k, ... (None: every step)

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.target,)

    @property
    def updates(self) -> tuple[str, ...]:
        return (f"{self.name}.filter",) if self.synapse is not None else ()

"""PES learning: decoders move against the error.

a_f <- c.a_f + (1 - c).a           (pre activity through the pre-synapse, c = exp(-dt/tau))
D   <- D - (kappa . dt / n_pre) . outer(error, a_f)
The update is applied after the step's reads of D, so it takes effect on the next step.
"""

from __future__ import annotations

from .core import Op, op


@op
class PES(Op):
    connection: str
    pre: str  # ensemble name
    n_pre: int
    error: str  # signal name
    error_index: tuple[int, ...] | None = None
    learning_rate: float = 1e-4
    pre_synapse: float | None = 0.005
    range: float = 1.0  # largest |output| and |error| (sizes fixed-point weights; floats ignore it)

    @property
    def reads(self) -> tuple[str, ...]:
        return (f"{self.pre}.act", self.error)

    @property
    def updates(self) -> tuple[str, ...]:
        return (f"{self.connection}.decoders", f"{self.name}.trace")

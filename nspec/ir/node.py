"""Host nodes.

passthrough:  out = in
sum:          out = sum_k in_k            (a single value)
function:     out = f(in, t)              (a safe expression of x and t)
"""

from __future__ import annotations

from .core import Op, op


@op
class Node(Op):
    size_in: int
    size_out: int
    node: str  # "passthrough", "sum" or "function"
    function: str | None = None

    @property
    def reads(self) -> tuple[str, ...]:
        return (f"{self.name}.in",)

    @property
    def writes(self) -> tuple[str, ...]:
        return (self.name,)

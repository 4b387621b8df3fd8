"""LTI: a general linear filter H(s) = num(s) / den(s), Nengo's LinearFilter (analog, zero-order hold).

Spec: ``{lti: {num: [b0, b1, ...], den: [a0, a1, ...]}}``, coefficients in
decreasing powers of s. It must be proper (len(num) <= len(den)) with a0 != 0, of at most 32 states;
it has len(den) - 1 states, and a passthrough D != 0 when len(num) == len(den).
Discrete: the zero-order hold of H(s). ``{num: [1], den: [tau, 1]}`` is a
lowpass of tau and is lowered as one (so it runs wherever a lowpass does,
loihi's chip included).
"""

from __future__ import annotations

from . import SYNAPSES, Param, SynapseKind

MAX_STATES = 32  # a bound on the work and memory a spec can ask for (A is n x n per group)


def _check(p) -> list[tuple[str, str, str]]:
    num, den = list(p["num"]), list(p["den"])
    if len(den) > MAX_STATES + 1:
        return [("den", f"{len(den)} coefficients: the filter has more than {MAX_STATES} states",
                 f"give den at most {MAX_STATES + 1} coefficients")]
    if den[0] == 0:
        return [("den", "the leading coefficient is 0", "den starts with the coefficient of the highest power "
                 "of s, which must be nonzero (drop leading zeros)")]
    if len(num) > len(den):
        return [("num", f"{len(num)} coefficients for a den of {len(den)}: the filter is not proper",
                 "give num at most as many coefficients as den")]
    return []


def _as_lowpass(p) -> float | None:
    """tau when H(s) = 1 / (tau s + 1) (num = [b], den = [a, b], a / b > 0)."""
    num, den = tuple(p["num"]), tuple(p["den"])
    if len(num) == 1 and len(den) == 2 and num[0] == den[1] != 0 and den[0] / den[1] > 0:
        return den[0] / den[1]
    return None


LTI = SYNAPSES.register(SynapseKind(
    name="lti",
    params=(Param("num", "coefficients"), Param("den", "coefficients")),
    transfer=lambda p: (tuple(p["num"]), tuple(p["den"])),
    check=_check,
    as_lowpass=_as_lowpass,
    doc="H(s) = num(s) / den(s)",
))

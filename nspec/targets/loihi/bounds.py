"""How far the chip's decoded readouts may be from the float model because of the fixed point chosen.

For a readout (a chip -> host connection from chip ensemble e, read as y = u / S): every
synapse weight is rounded to its step D_j = 2^(7 + e_j) (at most half a step off), every bias to
its step 2^b, and the rates of e's neurons snap to 1/(k dt). A worst case (every rounding the
same way, every neuron a whole snap step off) sums to about the output's whole scale and says
nothing; the compile states instead the 4-sigma bound of the rounding taken as what it is, an
error uniform in +-half a step, independent from weight to weight (the compile report prints it
per readout value; docs/loihi.md):

  Q_r = 4 sqrt(V_r)
  V_r = sum_j D_j^2 / 12 (rho_j c_r)^2                                  the readout's own weights
      + sum_i W_ri^2 (s_i^2 sJ_i^2 + z_i s_i sJ_i)                      its pre's currents
  sJ_i^2 = (sum_j D_j^2 / 12 rho_j^2) c_e^2 + (2^b / S_e)^2 / 12        e's input weights and bias
  c = dt / ((1 - k) S)                                                 accumulator units -> float units
  W_ri = m_ri D_i c_r                                                  the readout's weights, per Hz
  s_i = m_i / (J_i - J0)                                               neuron i's mean slope (Hz per
                                                                       unit current) from its threshold
                                                                       J0 to its current J_i at max rate
  z_i = m_i^2 dt / (1 - m_i dt)                                        one snap step at its max rate m_i

with rho_j the pre source's largest rate (a group's max rates; an on/off generator 2 rho; a host
neuron 1/dt), k the keep per step of each block's input synapse and S its block's scale. Snapping:
a current off by dJ moves a snapped rate by a whole step z or not at all, with probability
s dJ / z over neurons whose currents spread over the steps: a variance of z s dJ.
Q bounds the quantisation alone: the decoders' own error (each target's decoder solve) and the
spike noise of a finite run add to it when a run is compared with a float target.
"""

from __future__ import annotations

import numpy as np

from . import chip as chips
from .fixed import synapse_keep


def _rates_bound(chip: chips.Chip, t) -> np.ndarray:
    """Per pre column of table t, the largest rate (Hz) its source fires at."""
    n = t.w.shape[1] if hasattr(t, "w") else int(np.prod(t.in_shape))
    if t.pre_kind == "group":
        g = next(g for g in chip.groups if g.name == t.pre)
        return np.asarray(g.max_rate, float) if g.max_rate is not None else np.full(n, 1.0 / chip.dt)
    i = next(i for i in chip.inputs if i.name == t.pre)
    return np.full(n, 1.0 / chip.dt if i.spikes else min(2.0 * i.rate, 1.0 / chip.dt))


def _steps(t) -> np.ndarray:
    """Per pre column, the weight step D_j = 2^(7 + e_j) (accumulator units)."""
    n = t.w.shape[1] if hasattr(t, "w") else int(np.prod(t.in_shape))
    return 2.0 ** (7 + np.broadcast_to(np.asarray(t.exp, float), (n,)))


def _rounding_var(chip: chips.Chip, t) -> float:
    """sum_j D_j^2 / 12 rho_j^2: the variance of a row's accumulator input from rounding (accumulator units)."""
    return float(np.sum(_steps(t) ** 2 / 12.0 * _rates_bound(chip, t) ** 2))


def _scales(chip: chips.Chip, group: chips.Group) -> np.ndarray:
    s = np.ones(group.n)
    for b in chip.blocks:
        if b.group == group.name:
            s[b.lo:b.hi] = b.scale
    return s


def _current_sd(chip: chips.Chip, pre: chips.Group) -> np.ndarray:
    """sJ_i (module docstring) of each compartment of an ensemble group."""
    c = chip.dt / ((1 - synapse_keep(pre.du)) * _scales(chip, pre))
    var = sum((_rounding_var(chip, u) for u in chip.synapses if u.post == pre.name), 0.0) * c ** 2
    for b in chip.blocks:
        if b.group == pre.name:
            var[b.lo:b.hi] += (2.0 ** b.bias_exp / b.scale) ** 2 / 12.0
    return np.sqrt(var)


def _slopes(e, dt: float) -> np.ndarray:
    """s_i: the mean slope of each neuron's rate curve from its threshold to its current at max rate (Hz per unit)."""
    from ...kinds.neurons import NEURONS

    kind = NEURONS[e.neuron.kind]
    p = e.neuron.params()
    J = np.abs(np.asarray(e.gain, float)) + np.asarray(e.bias, float)
    curve = kind.unsnapped or kind.rates
    J0 = 1.0 if curve(np.array([1.0]), p, dt)[0] == 0 else 0.0  # lif kinds fire above 1, relu kinds above 0
    m = curve(J, p, dt)
    return m / np.maximum(J - J0, 1e-9)


def readout_bounds(graph) -> dict[str, np.ndarray]:
    """Q per readout value (module docstring), by readout source, for the readouts of chip ensembles."""
    from ...ir import Ensemble

    chip = chips.get(graph)
    if chip is None or "loihi_quantise" not in chip.passes:
        return {}
    groups = {g.name: g for g in chip.groups}
    ens = {e.name: e for e in graph.of_type(Ensemble)}
    out = {}
    for r in chip.readouts:
        g = groups[r.group]
        into = [t for t in chip.synapses if t.post == g.name]
        if not into or any(t.pre_kind != "group" or groups[t.pre].kind != "ensemble" or t.learned for t in into):
            continue
        c_r = chip.dt / ((1 - synapse_keep(g.du)) * _scales(chip, g))
        V = np.zeros(g.n)
        for t in into:
            pre = groups[t.pre]
            V[t.lo:t.hi] += _rounding_var(chip, t) * c_r[t.lo:t.hi] ** 2
            sJ, s = _current_sd(chip, pre), _slopes(ens[pre.source], chip.dt)
            m = np.asarray(pre.max_rate, float)
            z = m ** 2 * chip.dt / np.maximum(1.0 - m * chip.dt, 1e-9)
            W = np.asarray(t.w, float) * _steps(t)[None, :] * c_r[t.lo:t.hi, None]
            V[t.lo:t.hi] += (W ** 2) @ (s ** 2 * sJ ** 2 + z * s * sJ)
        out[r.source] = 4.0 * np.sqrt(V)
    return out


def text(graph) -> str:
    """The compile report's lines: each readout's bound."""
    b = readout_bounds(graph)
    if not b:
        return ""
    lines = ["  conformance: quantisation bound (4 sd) on each chip readout value, in its units (bounds.py):"]
    lines += [f"    {name}: +-{', '.join(f'{v:.3g}' for v in q)}" for name, q in b.items()]
    return "\n".join(lines) + "\n"

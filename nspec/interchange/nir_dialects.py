"""NIR dialects: the conventions each writer and reader of NIR files keeps beyond what NIR states.

NIR is continuous time: a spike is a Dirac delta of area 1 and there is no dt. The tools
that write and read it discretise it in their own ways (read from their NIR code,
snnTorch 1.0, Norse 1.1, nirtorch 2.6):

- **spike weights.** snnTorch and Norse apply a weight to a spike of value 1 in the step
  it fires; NIR to a delta of area 1, which over a step of dt is a value of 1/dt. A
  weight that takes spikes is therefore dt times smaller in NIR than in those tools.
- **dt.** snnTorch fixes dt = 1e-4 s and writes a LIF's r as tau / dt (so that its update
  is ``v <- beta v + I``), which gives a file's dt back; Norse's default is 1e-3 s and
  its LIFs have r = 1; nspec records its dt in the graph's metadata (``nspec_dt``); a
  generic NIR graph (nirtorch's) says nothing.
- **time constants.** snnTorch and Norse step a time constant with Euler,
  ``v <- (1 - dt / tau) v``; nspec integrates exactly, ``v <- exp(-dt / tau) v``. The time
  constant with the same decay per step is ``-dt / ln(1 - dt / tau)`` (0.5% below tau at
  tau = 100 dt, 5% at 10 dt); with it, and r unchanged, the two updates below threshold
  are the same.
- **Norse's tau.** Norse 1.1's exporter writes ``dt / tau_mem_inv``, which is dt times
  the time constant (2e-5 for 20 ms at its dt of 1 ms), for tau: nspec reads it as
  tau / dt. Norse's reader takes tau in seconds, as nspec writes it.
- **reset and floor.** All four reset to v_reset (nspec's neurons to 0); none but nspec's
  ``lif`` holds the voltage at 0 or above.
- **readers' quirks** (for ``nspec export --for``): snnTorch's and Norse's readers build
  ``torch.nn.Flatten(start_dim, end_dim)`` over a batch axis that NIR does not have;
  snnTorch reads neither ``Scale`` nor ``LI`` and reads ``IF`` as a leaky neuron (beta
  0.9); Norse ignores a LIF's r.

:func:`detect` picks the dialect of a file from its metadata, then its parameters;
``nspec import --dialect NAME`` forces one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..diagnostics import Diagnostic, Severity, SourceLoc


@dataclass(frozen=True)
class Dialect:
    name: str
    writer: str  # who writes and reads NIR this way, for the note
    unit_spikes: bool  # a weight applies to a spike of value 1 in its step (else to a delta of area 1)
    dt: float | None  # the writer's step when its files do not say it
    floor: float | None  # the voltage floor of the writer's LIF (None: none)
    flatten_batch: bool = False  # its reader flattens from start_dim over a batch axis (export: start_dim + 1)
    reads_scale: bool = True  # its reader takes NIR's Scale node
    reads_li: bool = True  # its reader takes NIR's LI node
    reads_if: bool = True  # its reader runs NIR's IF as an integrate-and-fire neuron
    lif_r: bool = True  # its reader takes a LIF's r (else r must be 1: folded into the weights before)
    reads_avgpool: bool = True  # its reader takes AvgPool2d (else SumPool2d, the weights after it / window)
    euler: bool = False  # it steps a time constant tau as v <- (1 - dt / tau) v (nspec: exp(-dt / tau))
    tau_times_dt: bool = False  # its writer stores dt * tau for tau (Norse 1.1's to_nir: dt / tau_mem_inv)
    input_batch: bool = False  # its writer keeps the sample's batch axis in an Input's shape (Norse: [1, n])

    def input_shape(self, value) -> tuple[int, ...]:
        shape = tuple(int(x) for x in np.asarray(value).reshape(-1))
        return shape[1:] if self.input_batch and len(shape) > 1 and shape[0] == 1 else shape

    def tau_in(self, tau: float, dt: float) -> float:
        """The nspec time constant whose exact decay over dt is this dialect's decay of ``tau`` (as written)."""
        tau = tau / dt if self.tau_times_dt else tau
        return -dt / math.log1p(-dt / tau) if self.euler and tau > dt else tau

    def tau_out(self, tau: float, dt: float) -> float:
        """The time constant this dialect steps as nspec's exact decay of ``tau`` over dt (inverse of tau_in)."""
        return dt / -math.expm1(-dt / tau) if self.euler else tau

    def spike_weight(self, dt: float) -> float:
        """The factor from this dialect's weight after a spiking node to NIR's (a delta of area 1)."""
        return dt if self.unit_spikes else 1.0


DIALECTS = {
    "nspec": Dialect("nspec", "nspec", unit_spikes=False, dt=None, floor=0.0),
    "nir": Dialect("nir", "NIR itself (nirtorch's generic graphs)", unit_spikes=False, dt=None, floor=None),
    "snntorch": Dialect("snntorch", "snnTorch 1.0", unit_spikes=True, dt=1e-4, floor=None, flatten_batch=True,
                        reads_scale=False, reads_li=False, reads_if=False, euler=True),
    "norse": Dialect("norse", "Norse 1.1", unit_spikes=True, dt=1e-3, floor=None, flatten_batch=True,
                     reads_scale=False, reads_li=False, lif_r=False, reads_avgpool=False, euler=True, tau_times_dt=True,
                     input_batch=True),
}
DEFAULT_DT = 1e-3


def _taus_and_r(graph) -> list[tuple[float, float]]:
    """(tau, r) of every neuron of every LIF-like node of the graph (subgraphs included)."""
    out = []
    for node in graph.nodes.values():
        if hasattr(node, "nodes"):
            out += _taus_and_r(node)
            continue
        tau = getattr(node, "tau", getattr(node, "tau_mem", None))
        r = getattr(node, "r", None)
        if tau is None or r is None or not hasattr(node, "v_threshold"):
            continue
        t, q = np.asarray(tau, float).reshape(-1), np.asarray(r, float).reshape(-1)
        if t.size and t.size == q.size and np.all(np.isfinite(t)) and np.all(q > 0):
            out += list(zip(t.tolist(), q.tolist()))
    return out


def _r_dt(graph) -> float | None:
    """The dt that r = tau / dt gives, when every LIF-like node agrees on one (r > 1, dt below 1 s)."""
    pairs = _taus_and_r(graph)
    if not pairs or any(r <= 1 for _, r in pairs):
        return None
    dts = [t / r for t, r in pairs]
    if not all(math.isclose(v, dts[0], rel_tol=1e-5) for v in dts):
        return None
    return float(f"{dts[0]:.6g}") if 0 < dts[0] < 1 else None  # float32 tau and r: 6 digits


def detect(graph, meta: dict, forced: str | None = None) -> tuple[Dialect, float, str]:
    """(dialect, the file's dt, why) for a graph and its metadata; ``forced``: the dialect's name."""
    if forced is not None:
        d = DIALECTS[forced]
        dt = float(meta["nspec_dt"]) if forced == "nspec" and "nspec_dt" in meta else (_r_dt(graph) or d.dt)
        return d, dt or DEFAULT_DT, f"--dialect {forced}"
    if meta.get("nspec_for") in DIALECTS:  # nspec wrote it for another reader (its time constants in seconds)
        d = dataclasses.replace(DIALECTS[str(meta["nspec_for"])], tau_times_dt=False, input_batch=False)
        return d, d.dt or float(meta.get("nspec_dt", DEFAULT_DT)), f"nspec export --for {d.name}"
    if "nspec_dt" in meta:
        return DIALECTS["nspec"], float(meta["nspec_dt"]), "the graph's metadata (nspec_dt)"
    dt = _r_dt(graph)
    if dt is not None:
        return DIALECTS["snntorch"], dt, f"every LIF has r = tau / dt with dt = {dt:g} s (snnTorch's exporter)"
    pairs = _taus_and_r(graph)
    if pairs and all(r == 1 for _, r in pairs) and max(t for t, _ in pairs) < 1e-4:
        return DIALECTS["norse"], DIALECTS["norse"].dt, ("every LIF has r = 1 and tau below 0.1 ms: Norse's exporter, "
                                                         "which writes dt * tau for tau")
    return DIALECTS["nir"], DEFAULT_DT, "no metadata and no r = tau / dt: a generic NIR graph"


def note(path: str, d: Dialect, dt: float, why: str, run_dt: float | None, has_spike_weights: bool) -> Diagnostic:
    """The one note that says what the import assumed."""
    parts = [f"read as {d.writer}'s NIR ({why})"]
    if d.name == "nir" and run_dt is None:
        parts.append(f"dt {dt:g} s assumed (NIR has none; give --dt)")
    else:
        parts.append(f"dt {dt:g} s")
    if d.tau_times_dt:
        parts.append(f"tau as written divided by dt ({d.writer}'s exporter writes dt * tau)")
    if d.euler:
        parts.append(f"time constants tau as -dt / ln(1 - dt / tau) (the same decay per step as {d.writer}'s Euler "
                     "step)")
    if d.unit_spikes and has_spike_weights:
        parts.append(f"weights after spiking nodes times dt = {dt:g} ({d.writer} applies a weight to a spike of "
                     "value 1, nspec and NIR to a delta of area 1)")
    parts.append("reset to 0")
    parts.append("no voltage floor (min_voltage: null), as the file's neurons" if d.floor is None
                 else f"the voltage floor min_voltage {d.floor:g}")
    return Diagnostic("NS467", "; ".join(parts), loc=SourceLoc(str(path), 1, 1), severity=Severity.NOTE,
                      notes=(f"force another reading with --dialect {{{', '.join(DIALECTS)}}}",))


def floor_params(d: Dialect) -> dict:
    """The neuron parameters that give an imported LIF the dialect's voltage floor (``min_voltage``: None for
    none, as NIR's LIF has none; nspec's own files keep its lif's default floor, 0)."""
    return {} if d.floor == 0.0 else {"min_voltage": d.floor}

"""Hardware profiles: the limits and number formats of a Loihi-like chip, read from data files.

A profile is a YAML or JSON file with the keys of ``profiles/loihi1.yaml``. It is
read in this one place; every pass and the emulator take the resulting
:class:`Profile`. A name without a suffix or slash is a shipped profile; anything
else is a path, relative to the spec's folder and inside its project root (read
through :mod:`nspec.files`). Problems are NS403 diagnostics at the spec's
``profile`` line; a file that is not a profile is named, never quoted.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from pathlib import Path
from typing import Any


from ... import files
from ...diagnostics import Diagnostic, NSpecError, SourceLoc
from ...schema.loader import load_text

HERE = Path(__file__).parent / "profiles"

# section -> key -> type (every key is required, so a typo is caught)
SCHEMA: dict[str, dict[str, type]] = {
    "chip": {"cores": int},
    "board": {"max_chips": int},
    "core": {"compartments": int, "input_axons": int, "output_axons": int, "synapse_words": int,
             "word_bits": int, "compartment_configs": int, "threshold_configs": int,
             "synapse_configs": int, "trace_configs": int},
    "synapse_cost": {"chunk_weights": int, "weight_bits": int, "header_bits": int},
    "formats": {"decay_bits": int, "weight_mantissa": int, "weight_exp": list, "vth_mantissa_bits": int,
                "vth_exp": int, "bias_mantissa_bits": int, "bias_exp_max": int, "accumulator_bits": int,
                "state_bits": int, "refractory_max": int},
    "learning": {"trace_every": int, "weight_every": int, "error_scale": int, "error_clip": int,
                 "trace_max": int},
    "io": {"input_rate": float, "decode_pairs": int},
    "mesh": {"cores_per_tile": int, "tiles_x": int, "tiles_y": int},
}

# the cost model's table (:mod:`.cost`): energy in pJ, time in ns, power in mW; each entry is
# {value: number >= 0, source: text}, the source being the publication (table, page) or the assumption
COST_KEYS = ("synop_energy", "synop_time", "update_active_energy", "update_idle_energy", "update_active_time",
             "update_idle_time", "spike_energy", "spike_time", "hop_x_energy", "hop_y_energy", "hop_x_time",
             "hop_y_time", "learn_energy", "learn_time", "barrier_time_one_tile", "barrier_time_all_tiles",
             "barrier_energy", "static_power", "io_message_energy", "io_message_time", "io_spike_energy",
             "io_spike_time")

# what the emulator represents (int64 state and accumulators, int16 weight mantissas) and what is physical:
# the largest value of each integer key (the smallest is 1, weight_exp aside); a default for the others
LIMITS: dict[str, int] = {"cores": 4096, "max_chips": 65536, "cores_per_tile": 4096, "tiles_x": 4096,
                          "tiles_y": 4096, "word_bits": 1024, "decay_bits": 24, "weight_mantissa": 32767,
                          "vth_mantissa_bits": 31, "vth_exp": 31, "bias_mantissa_bits": 31, "bias_exp_max": 31,
                          "accumulator_bits": 48, "state_bits": 48, "refractory_max": 32767}
MAX_COUNT = 2 ** 24  # any other integer key: per-core resources, learning epochs and scales
MAX_BITS = 62  # a product of two formats' values must stay inside int64
# a cost is per event (pJ, ns) or of the chip (mW): these bounds are far above any chip, and keep every
# estimate finite (10 million steps of a full board's events stay below 1e40)
MAX_COST = {"energy": 1e9, "time": 1e9, "power": 1e6}


def _limit(key: str) -> int:
    return LIMITS.get(key, MAX_COUNT)


def _check_formats(data: dict, fail) -> None:
    """The formats' widths together: what the emulator's int64 arithmetic holds."""
    f = data["formats"]
    exp = f["weight_exp"]
    if not (len(exp) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in exp)
            and -32 <= exp[0] <= exp[1] <= 24):
        raise fail("formats.weight_exp must be [low, high] with -32 <= low <= high <= 24")
    pairs = (("state_bits", f["state_bits"] + f["decay_bits"]), ("vth_exp", f["vth_mantissa_bits"] + f["vth_exp"]),
             ("bias_exp_max", f["bias_mantissa_bits"] + f["bias_exp_max"]),
             ("weight_exp", 7 + exp[1] + int(f["weight_mantissa"]).bit_length() + 14))
    for key, bits in pairs:
        if bits > MAX_BITS:
            raise fail(f"formats.{key} with its mantissa or decay needs {bits} bits; the emulator computes in "
                       f"{MAX_BITS + 1}-bit integers")


# per-core resources the allocator packs (name -> core key); all additive per block
RESOURCES = ("compartments", "input_axons", "output_axons", "synapse_words", "compartment_configs",
             "threshold_configs", "synapse_configs", "trace_configs")


@dataclass(frozen=True)
class Profile:
    name: str
    data: dict[str, Any]  # the checked file contents

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.data[section]

    @property
    def capacity(self) -> dict[str, int]:
        return {r: int(self.data["core"][r]) for r in RESOURCES}

    @property
    def cores_per_chip(self) -> int:
        return int(self.data["chip"]["cores"])

    def cost(self, key: str) -> float:
        """A value of the cost table (pJ, ns or mW; see COST_KEYS)."""
        return float(self.data["cost"][key]["value"])


def shipped() -> list[str]:
    return sorted(p.stem for p in HERE.glob("*.yaml"))


def _fail(msg: str, notes: tuple[str, ...] = (), loc: SourceLoc | None = None, code: str = "NS403") -> NSpecError:
    return NSpecError([Diagnostic(code, msg, loc, "targets.loihi.profile" if loc else None, notes)])


def check(data: Any, where: str, loc: SourceLoc | None = None) -> dict[str, Any]:
    def fail(msg: str, notes: tuple[str, ...] = ()) -> NSpecError:
        return _fail(msg, notes, loc)

    if not isinstance(data, dict):
        raise fail(f"hardware profile {where} is not a mapping")
    for section, keys in SCHEMA.items():
        sec = data.get(section)
        if not isinstance(sec, dict):
            raise fail(f"hardware profile {where} has no '{section}' section",
                        (f"'{section}' needs: " + ", ".join(keys),))
        for key, typ in keys.items():
            if key not in sec:
                raise fail(f"hardware profile {where}: '{section}.{key}' is missing")
            v = sec[key]
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) if typ is float \
                else isinstance(v, typ)
            if typ is int and ok and not 0 < v <= _limit(key):
                raise fail(f"hardware profile {where}: '{section}.{key}' must be from 1 to {_limit(key)} (got {v})")
            if typ is float and ok and not 0 < v <= 1e9:
                raise fail(f"hardware profile {where}: '{section}.{key}' must be > 0 and at most 1e9 (got {v})")
            if not ok:
                raise fail(f"hardware profile {where}: '{section}.{key}' must be {typ.__name__} (got {v!r})")
        for key in sec:
            if key not in keys:
                raise fail(f"hardware profile {where}: unknown key '{section}.{key}'",
                            ("valid: " + ", ".join(keys),))
    _check_cost(data.get("cost"), where, fail)
    mesh = data["mesh"]
    if mesh["cores_per_tile"] * mesh["tiles_x"] * mesh["tiles_y"] < data["chip"]["cores"]:
        raise fail(f"hardware profile {where}: the mesh (mesh.tiles_x x tiles_y tiles of cores_per_tile cores) "
                   "holds fewer cores than chip.cores")
    _check_formats(data, lambda msg: fail(f"hardware profile {where}: {msg}"))
    return data


def _check_cost(cost: Any, where: str, fail) -> None:
    if not isinstance(cost, dict):
        raise fail(f"hardware profile {where} has no 'cost' section",
                   ("'cost' needs, each as {value: number, source: text}: " + ", ".join(COST_KEYS),))
    for key in COST_KEYS:
        e = cost.get(key)
        if e is None:
            raise fail(f"hardware profile {where}: 'cost.{key}' is missing")
        v = e.get("value") if isinstance(e, dict) else None
        kind = next(k for k in MAX_COST if f"_{k}" in f"_{key}")
        most, unit = MAX_COST[kind], {"energy": "pJ", "time": "ns", "power": "mW"}[kind]
        if not (isinstance(e, dict) and set(e) == {"value", "source"} and isinstance(e["source"], str)
                and e["source"].strip() and isinstance(v, (int, float)) and not isinstance(v, bool)
                and math.isfinite(v) and 0 <= v <= most):
            raise fail(f"hardware profile {where}: 'cost.{key}' must be {{value: number from 0 to {most:g} "
                       f"{unit}, source: text}}",
                       ("the source names the publication (table, page), or says it is an assumption and why",))
    for key in cost:
        if key not in COST_KEYS:
            raise fail(f"hardware profile {where}: unknown key 'cost.{key}'", ("valid: " + ", ".join(COST_KEYS),))


def load(ref: str = "loihi1", spec_file: str | None = None, root: str | Path | None = None,
         loc: SourceLoc | None = None) -> Profile:
    """The profile named ``ref`` (shipped) or at path ``ref`` (relative to the spec file's folder and
    inside the project ``root``). Problems are reported at ``loc`` (the spec's profile line), by path
    and kind: the file's content is never echoed."""
    if "/" not in ref and "\\" not in ref and not ref.endswith((".yaml", ".yml", ".json")):
        path = HERE / f"{ref}.yaml"
        if not path.is_file():
            raise _fail(f"no shipped hardware profile '{ref}'", ("shipped: " + ", ".join(shipped()),
                                                                 "or give a path to a profile file"), loc)
    else:
        base = Path(spec_file).parent if spec_file and not spec_file.startswith("<") else Path.cwd()
        try:
            path = files.resolve(ref, base, root if root is not None else files.project_root(base))
            text = files.read_text(path)
        except files.FileProblem as e:
            raise _fail(f"hardware profile: {e.message}", e.notes, loc, e.code or "NS403") from None
        try:  # the spec loader's limits; its located errors would quote the file, so only say what it is
            data = load_text(text, str(path)).data
        except NSpecError as e:
            raise _fail(f"hardware profile '{path}' is not a YAML or JSON mapping ({e.codes[0]})",
                        ("a profile has the sections of the shipped loihi1 profile",), loc) from None
        return Profile(name=str(data.get("name", path.stem)), data=check(data, f"'{path}'", loc))
    data = check(load_text(path.read_text(encoding="utf-8"), str(path)).data, str(path))
    return Profile(name=str(data.get("name", path.stem)), data=data)


def from_data(data: dict[str, Any]) -> Profile:
    return Profile(name=str(data.get("name", "profile")), data=check(data, "(stored)"))

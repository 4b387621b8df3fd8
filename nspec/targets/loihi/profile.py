"""Hardware profiles: the limits and number formats of a Loihi-like chip, read from data files.

A profile is a YAML or JSON file with the keys of ``profiles/loihi1.yaml``. It is
read in this one place; every pass and the emulator take the resulting
:class:`Profile`. A name without a suffix or slash is a shipped profile; anything
else is a path, relative to the spec's folder. Problems are NS403 diagnostics.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


from ...diagnostics import Diagnostic, NSpecError
from ...schema.loader import load_file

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
}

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


def shipped() -> list[str]:
    return sorted(p.stem for p in HERE.glob("*.yaml"))


def _fail(msg: str, notes: tuple[str, ...] = ()) -> NSpecError:
    return NSpecError([Diagnostic("NS403", msg, notes=notes)])


def check(data: Any, where: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise _fail(f"hardware profile {where} is not a mapping")
    for section, keys in SCHEMA.items():
        sec = data.get(section)
        if not isinstance(sec, dict):
            raise _fail(f"hardware profile {where} has no '{section}' section",
                        (f"'{section}' needs: " + ", ".join(keys),))
        for key, typ in keys.items():
            if key not in sec:
                raise _fail(f"hardware profile {where}: '{section}.{key}' is missing")
            v = sec[key]
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) if typ is float else isinstance(v, typ)
            if typ is int and ok and v <= 0 and key not in ("weight_exp",):
                raise _fail(f"hardware profile {where}: '{section}.{key}' must be > 0 (got {v})")
            if not ok:
                raise _fail(f"hardware profile {where}: '{section}.{key}' must be {typ.__name__} (got {v!r})")
        for key in sec:
            if key not in keys:
                raise _fail(f"hardware profile {where}: unknown key '{section}.{key}'",
                            ("valid: " + ", ".join(keys),))
    lo, hi = data["formats"]["weight_exp"]
    if not lo <= hi:
        raise _fail(f"hardware profile {where}: formats.weight_exp must be [low, high]")
    return data


def load(ref: str = "loihi1", spec_file: str | None = None) -> Profile:
    """The profile named ``ref`` (shipped) or at path ``ref`` (relative to the spec file's folder)."""
    if "/" not in ref and "\\" not in ref and not ref.endswith((".yaml", ".yml", ".json")):
        path = HERE / f"{ref}.yaml"
        if not path.is_file():
            raise _fail(f"no shipped hardware profile '{ref}'", ("shipped: " + ", ".join(shipped()),
                                                                 "or give a path to a profile file"))
    else:
        path = Path(ref)
        if not path.is_absolute() and spec_file:
            path = Path(spec_file).parent / path
        if not path.is_file():
            raise _fail(f"hardware profile file {path} does not exist")
    # read with the spec loader: the same limits and located errors as a spec (JSON is YAML)
    data = load_file(path).data
    data = check(data, str(path))
    return Profile(name=str(data.get("name", path.stem)), data=data)


def from_data(data: dict[str, Any]) -> Profile:
    return Profile(name=str(data.get("name", "profile")), data=check(data, "(stored)"))

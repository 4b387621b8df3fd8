"""Target options in their typed form: what passes and simulators read.

A target's options are the fields of its model under ``targets:`` in the schema
(``CpuOptions``, ``TorchOptions``, ``LoihiOptions`` in :mod:`nspec.schema.models`);
:func:`options_class` turns that model into a frozen dataclass with the same
fields and defaults, so a pass reads ``ctx.options.profile`` and an option that
is not declared cannot be read. A target without a model has no options.

:func:`resolve` merges, in order: the defaults, the spec's ``targets:`` block, and
the overrides given from Python (``compile_spec(options={...})``) or the CLI
(``--option KEY=VALUE``). An override that names no option is NS430 (the note
lists the valid ones); a value the model refuses is NS431.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from ..diagnostics import Diagnostic, NSpecError, did_you_mean, one_of
from . import models as m


def options_model(target: str) -> type[BaseModel] | None:
    """The schema model of ``target``'s options (``targets: <target>:``), or None if it has none."""
    field = m.Targets.model_fields.get(target)
    return field.annotation if field is not None else None


@functools.cache
def options_class(target: str) -> type:
    """The frozen dataclass ``<Model>`` with the fields and defaults of ``target``'s options model."""
    model = options_model(target)
    fields = [] if model is None else [
        (name, f.annotation, dataclasses.field(default=f.get_default(call_default_factory=True)))
        for name, f in model.model_fields.items()]
    name = model.__name__ if model is not None else f"{target.capitalize()}Options"
    return dataclasses.make_dataclass(name, fields, frozen=True, slots=True, kw_only=True,
                                      namespace={"__module__": __name__})


def resolve(target: str, spec_options: Any = None, overrides: Mapping[str, Any] | None = None):
    """The typed options of ``target``: defaults, then ``spec_options`` (the spec's model, a dict or
    None), then ``overrides``; raises NSpecError NS430 (unknown option) or NS431 (invalid value)."""
    model, cls = options_model(target), options_class(target)
    valid = [f.name for f in dataclasses.fields(cls)]
    given = dict(overrides or {})
    unknown = [k for k in given if k not in valid]
    if unknown:
        hint = did_you_mean(unknown[0], valid)
        raise NSpecError([Diagnostic(
            "NS430", f"target '{target}' has no option '{unknown[0]}'" + (f"; {hint}" if hint else ""),
            notes=(one_of(valid),))])
    if isinstance(spec_options, BaseModel):
        spec_options = spec_options.model_dump()
    data = {**(spec_options or {}), **given}
    if model is None:
        return cls()
    try:
        checked = model.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "options"
        raise NSpecError([Diagnostic("NS431", f"target '{target}' option '{key}' cannot be {err['input']!r}",
                                     notes=(err["msg"],))]) from None
    return cls(**{k: getattr(checked, k) for k in valid})


def as_dict(options) -> dict[str, Any]:
    """The options as a plain dict (for the artifact's manifest and the simulators)."""
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}

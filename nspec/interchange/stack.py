"""An imported layer stack, and writing it as a spec (``-o``) or into one (``--into``).

Every importer of a feed-forward net (ONNX, Keras, NIR) builds an
:class:`ImportedStack`: the spec entries of its layers in order, the weights
file's arrays (``layer{i}.kernel`` / ``layer{i}.bias``, in the stack's
``layout``) and the input shape, channels-last as nspec signals are. Writing
goes through nspec/outputs.py: atomic, and an existing file is replaced only
when nspec wrote it (a spec that starts with :data:`MARK`, an ``.npz``);
``--into`` edits the named spec in place, as asked, and nothing is written
unless the edited spec then validates.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import outputs
from ..diagnostics import NSpecError
from ..schema import yaml_text
from . import problem

MARK = "# written by nspec import"
SPEC = outputs.looks_like(MARK.encode())


@dataclass
class ImportedStack:
    source: str  # the file it came from, for messages and the spec's comment
    input_shape: tuple[int, ...]  # channels-last, as the stack's input signal
    layout: str  # of the weights: channels_first (ONNX, PyTorch, NIR) or channels_last (Keras)
    layers: list[dict] = field(default_factory=list)  # spec entries; weighted ones carry "neuron": None if linear
    weights: dict[str, np.ndarray] = field(default_factory=dict)
    neuron: dict | None = None  # the stack's neuron when the file says which (NIR); else the command's choice
    scale_firing_rates: float | None = None
    dt: float | None = None
    warnings: list = field(default_factory=list)  # NS466: where the file's model and the stack differ

    def add(self, entry: dict, kernel: np.ndarray | None = None, bias: np.ndarray | None = None) -> int:
        """Append a layer (with its weights in ``layout``); its index."""
        i = len(self.layers)
        self.layers.append(entry)
        if kernel is not None:
            self.weights[f"layer{i}.kernel"] = np.asarray(kernel, dtype=np.float64)
            if bias is not None:
                self.weights[f"layer{i}.bias"] = np.asarray(bias, dtype=np.float64).reshape(-1)
        return i

    @property
    def size(self) -> int:
        return int(np.prod(self.input_shape))

    def block(self, input_ref: str, weights: str, neuron: dict, scale: float) -> dict:
        """The ``layers.NAME`` mapping of a spec."""
        weighted = [i for i, e in enumerate(self.layers) if f"layer{i}.kernel" in self.weights]
        with_bias = [i for i in weighted if f"layer{i}.bias" in self.weights]
        stack_bias = bool(with_bias) and len(with_bias) >= len(weighted) / 2
        entries = []
        for i, e in enumerate(self.layers):
            e = dict(e)
            if i in weighted and (i in with_bias) != stack_bias:
                e["bias"] = i in with_bias
            entries.append(e)
        out = {"input": input_ref, "input_shape": list(self.input_shape), "weights": weights,
               "layout": self.layout, "neuron": self.neuron or neuron}
        scale = self.scale_firing_rates if self.scale_firing_rates is not None else scale
        if scale != 1:
            out["scale_firing_rates"] = scale
        out["bias"] = stack_bias
        out["stack"] = entries
        return out

    def npz(self) -> bytes:
        return outputs.npz_bytes({k: np.ascontiguousarray(v) for k, v in self.weights.items()})


def spec_text(data: dict) -> str:
    """``data`` as YAML, each layer entry and shape on one line (``- {type: dense, units: 2}``)."""
    import yaml

    flows: dict[str, str] = {}

    def flow(value) -> str:
        key = f"__flow{len(flows)}__"
        flows[key] = yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=10_000).strip()
        return key

    def walk(d):
        for k, v in d.items():
            if k == "stack":
                d[k] = [flow(e) for e in v]
            elif k in ("input_shape", "host") or (k == "neuron" and isinstance(v, dict)):
                d[k] = flow(v)
            elif isinstance(v, dict):
                walk(v)

    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    walk(data)
    text = yaml_text(data)
    for key, value in flows.items():
        text = text.replace(key, value)
    return text


def _name(text: str) -> str:
    n = re.sub(r"\W", "_", text)
    return n if re.match(r"[A-Za-z_]", n) else f"m_{n}"


def write_spec(imp: ImportedStack, spec_path: str, name: str, neuron: dict, scale: float,
               weights: str | None = None, root=None, targets: dict | None = None) -> tuple[Path, Path]:
    """A new spec: a host input of the model's input shape, the stack, a probe of its output, and ``targets``
    (per-target options) when given."""
    from ..schema import loads

    spec_path = Path(spec_path)
    weights = weights or f"{spec_path.stem}_{name}.npz"
    data = {"nspec": 1, "name": _name(spec_path.stem), "dt": imp.dt or 0.001, "seed": 0,
            "inputs": {"x": {"host": list(imp.input_shape)}},
            "layers": {name: imp.block("x", weights, neuron, scale)},
            "probes": {name: {"of": name}}, **({"targets": targets} if targets else {})}
    text = f"{MARK} from {Path(imp.source).name}\n" + spec_text(data)
    def check(new_text, path):
        return loads(new_text, path=path, root=root)

    return _write(imp, spec_path, text, weights, replaces=SPEC, check=check, root=root)


def add_to_spec(imp: ImportedStack, spec_path: str, name: str, neuron: dict, scale: float,
                input_ref: str | None = None, weights: str | None = None, root=None) -> tuple[Path, Path]:
    """The stack added to an existing spec's ``layers:`` (its text edited, comments kept)."""
    from ..files import FileProblem, read_text
    from ..schema import load, loads

    spec_path = Path(spec_path)
    try:
        text = read_text(spec_path)
    except FileProblem as e:
        raise problem(e.code or "NS100", e.message, *e.notes) from None
    ls = load(spec_path, root=root)  # the spec as it is must be valid first
    if name in ls.spec.layers or name in ls.facts.kinds:
        raise problem("NS464", f"'{spec_path}' already has an object named '{name}'", "give another --layers NAME")
    if input_ref is None:
        input_ref = _pick_input(ls, imp.size, spec_path)
    weights = weights or f"{name}.npz"
    block = spec_text({name: imp.block(input_ref, weights, neuron, scale)})
    text = _insert_layers(text, block, spec_path)

    def check(new_text, path):
        return loads(new_text, path=path, root=root)

    return _write(imp, spec_path, text, weights, replaces=None, check=check, root=root)


def _pick_input(ls, size: int, spec_path: Path) -> str:
    kinds = ls.facts.kinds
    fits = sorted(n for n, s in ls.facts.sizes.items() if s == size and kinds.get(n) in ("inputs", "sensors", "nodes"))
    if len(fits) != 1:
        what = f"several sources of size {size} ({', '.join(fits)})" if fits else f"no input or sensor of size {size}"
        raise problem("NS464", f"'{spec_path}' has {what} for the imported model's input",
                      "name the stack's input with --input SOURCE")
    return fits[0]


def _insert_layers(text: str, block: str, spec_path: Path) -> str:
    """``block`` (the stack's ``NAME: ...`` mapping) under the spec's top-level ``layers:``, or a new one."""
    lines = text.splitlines(keepends=True)
    at = [i for i, ln in enumerate(lines) if re.match(r"layers\s*:", ln)]
    if not at:
        sep = "" if not text or text.endswith("\n") else "\n"
        return text + sep + "layers:\n" + _indent(block, "  ")
    i = at[0]
    if not re.fullmatch(r"layers\s*:\s*(#.*)?\n?", lines[i]):
        raise problem("NS464", f"'{spec_path}' writes its layers: in flow style on line {i + 1}; "
                      "nspec import adds to a block-style layers: mapping only",
                      "write layers: as a block (one stack per indented key), or add the stack by hand")
    indent = "  "
    for ln in lines[i + 1:]:
        if ln.strip() and not ln.lstrip().startswith("#"):
            m = re.match(r"( +)\S", ln)
            indent = m.group(1) if m else indent
            break
    return "".join(lines[:i + 1]) + _indent(block, indent) + "".join(lines[i + 1:])


def _indent(block: str, indent: str) -> str:
    return "".join(indent + ln if ln.strip() else ln for ln in block.splitlines(keepends=True))


def _write(imp: ImportedStack, spec_path: Path, text: str, weights: str, replaces, check,
           root=None) -> tuple[Path, Path]:
    """Write one stack's weights beside the spec and then the spec (:func:`write_all`)."""
    write_all(imp.source, spec_path, text, [(weights, imp.npz())], replaces, check, root)
    return spec_path, spec_path.parent / weights


def write_all(source: str, spec_path: Path, text: str, arrays: list[tuple[str, bytes]], replaces, check,
              root=None) -> None:
    """Check every destination, then write the weights files (name beside the spec, .npz bytes), check the new
    spec text, and write it; on a failed check every weights file is put back as it was. Nothing is written
    before the checks: each weights path inside the project root (NS125), no file an input, an existing spec
    one nspec import wrote, existing weights an .npz nspec wrote."""
    paths = [spec_path.parent / name for name, _ in arrays]
    for p in paths:
        outputs.refuse_inputs(p, [source, spec_path])
    outputs.refuse_inputs(spec_path, [source])
    for name, _ in arrays:
        _inside_root(name, spec_path, root)
    if replaces is not None and spec_path.is_file() and not outputs.ours(spec_path, replaces):
        raise problem("NS120", f"will not replace {spec_path}: it is not a spec nspec import wrote",
                      "give a new file name, or remove the file first")
    for p in paths:
        if os.path.lexists(p) and (p.is_symlink() or not outputs.NPZ(p)):
            raise problem("NS120", f"will not replace {p}: it is not a weights file nspec wrote",
                          "give another name with --weights, or remove the file first")
    olds = [p.read_bytes() if p.is_file() else None for p in paths]
    for p, (_, data) in zip(paths, arrays):
        outputs.write_file(p, data, replaces=outputs.NPZ)
    try:
        check(text, str(spec_path))
    except NSpecError as e:
        for p, old in zip(paths, olds):
            if old is None:
                p.unlink(missing_ok=True)
            else:
                outputs.write_file(p, old)
        raise _not_written(e, source, spec_path) from None
    outputs.write_file(spec_path, text, replaces=replaces)


def _inside_root(weights: str, spec_path: Path, root) -> None:
    """NS125 (before anything is written) when the weights file would lie outside the spec's project root."""
    from .. import files

    folder = spec_path.resolve().parent
    try:
        files.resolve(weights, folder, root or files.project_root(folder))
    except files.FileProblem as e:
        raise problem(e.code or "NS125", f"--weights: {e.message}", *e.notes) from None


def _not_written(e: NSpecError, source: str, spec_path: Path) -> NSpecError:
    """The check of a spec text that was never written, as NS462 naming the model file (not lines of a file
    that does not exist, or that still holds its old text)."""
    from ..diagnostics import Diagnostic

    diags = [Diagnostic("NS462", f"the stack imported from '{source}' does not make a valid spec: "
                        f"{d.code} {d.message}" + (f" (at {d.path})" if d.path else ""),
                        notes=(*d.notes, f"nothing was written to {spec_path}"))
             for d in e.diagnostics if d.is_error] or list(e.diagnostics)
    return NSpecError(diags)

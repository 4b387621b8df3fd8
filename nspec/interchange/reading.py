"""Reading an imported model's data: every array declared, and the total held checked, before any is read.

Every importer (ONNX, Keras, NIR) reads through this module. It guarantees that:

- the model file is a regular file of at most :data:`MAX_MODEL_BYTES`, read once
  (:func:`model_bytes`);
- a :class:`Holding` adds up what the import will hold before it reads any array:
  the model file's bytes, and for each array it will read its declared values
  (its uncompressed size: an HDF5 dataset's shape, never its stored bytes), as
  read, as float64 and in the weights file written. An ONNX tensor stored
  outside the model counts each time a tensor refers to it, and the outside
  file once more as read. Arrays the import does not use (a Keras layer the
  model never calls, an ONNX initializer no node takes) are not counted, and not
  read. Over the memory budget (``--max-memory``, ``$NSPEC_MAX_MEMORY``, half the
  RAM: :class:`nspec.budget.Budget`) is NS405 naming the file and the largest
  arrays; one array over :data:`MAX_TENSOR_VALUES` values is NS460;
- an HDF5 file (NIR, a ``.keras`` file's weights) is walked before anything reads
  its data (:func:`walk_hdf5`): links to other files or objects, external or
  virtual storage and non-numeric data are refused (NS460), and each dataset's
  declared size is returned for the caller to declare what it will read.
"""

from __future__ import annotations

import io
import math

from .. import files
from ..budget import BASE_BYTES, Budget, human
from ..diagnostics import Diagnostic, NSpecError
from . import MAX_MODEL_BYTES, MAX_TENSOR_VALUES, need, problem

MAX_OBJECTS = 100_000  # HDF5 groups and datasets in one file
F8 = 8


def model_bytes(path: str) -> bytes:
    """The model file's bytes (a regular file of at most MAX_MODEL_BYTES; NS460 / NS105 / NS126 otherwise)."""
    try:
        return files.read_bytes(path, MAX_MODEL_BYTES)
    except files.FileProblem as e:
        raise problem(e.code or "NS460", e.message, *e.notes) from None


class Holding:
    """The bytes an import will hold, declared array by array before any is read, against the memory budget."""

    def __init__(self, path: str, max_memory: int | str | None = None, file_bytes: int = 0):
        self.path = str(path)
        try:
            self.budget = Budget.default(memory=max_memory).memory
        except ValueError as e:
            raise problem("NS117", f"--max-memory: {e}") from None
        self.total = BASE_BYTES + 2 * file_bytes  # the file as read and as parsed
        self.parts: list[tuple[int, str]] = []

    def declare(self, values: int, itemsize: int, what: str) -> None:
        """An array of ``values`` values of ``itemsize`` bytes that the import will read: held as read, as
        float64 and in the weights file. NS460 for one over MAX_TENSOR_VALUES, NS405 when the total is over."""
        if values < 0 or values > MAX_TENSOR_VALUES:
            raise problem("NS460", f"{what} in '{self.path}' declares {values} values; the limit is "
                          f"{MAX_TENSOR_VALUES} values an array")
        self.hold(values * (itemsize + 2 * F8), what)

    def hold(self, nbytes: int, what: str) -> None:
        """``nbytes`` more held (an outside data file as read); NS405 when the total is over the budget."""
        self.total += nbytes
        self.parts.append((nbytes, what))
        if self.total > self.budget:
            largest = sorted(self.parts, reverse=True)[:3]
            raise NSpecError([Diagnostic(
                "NS405", f"importing '{self.path}' needs about {human(self.total)} of memory for its arrays; the "
                f"budget is {human(self.budget)}",
                notes=("largest: " + "; ".join(f"{w} ~{human(b)}" for b, w in largest),
                       "a model file this small cannot hold that much: its arrays repeat or are compressed; "
                       "or raise the budget with --max-memory (or $NSPEC_MAX_MEMORY)"))])


def walk_hdf5(data: bytes, path: str, what: str = "a NIR file") -> dict[str, tuple[int, int]]:
    """Every dataset of the HDF5 file ``data`` as {name: (declared values, itemsize)}, walked before anything
    reads its data; links, outside storage and non-numeric data are NS460."""
    h5py = need("h5py")
    try:
        f = h5py.File(io.BytesIO(data), "r")
    except Exception:  # noqa: BLE001 - h5py's errors for a file that is not HDF5
        raise problem("NS460", f"'{path}' is not {what} (not HDF5)") from None
    try:
        with f:
            return _walk(h5py, f, path)
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as e:  # h5py's errors for a damaged file
        raise problem("NS460", f"'{path}' is a damaged HDF5 file ({type(e).__name__})") from None


def _walk(h5py, f, path: str) -> dict[str, tuple[int, int]]:
    out: dict[str, tuple[int, int]] = {}
    stack, seen = [f], 0
    while stack:
        g = stack.pop()
        for key in list(g.keys()):
            seen += 1
            if seen > MAX_OBJECTS:
                raise problem("NS460", f"'{path}' holds over {MAX_OBJECTS} objects")
            link = g.get(key, getlink=True)
            if not isinstance(link, h5py.HardLink):
                raise problem("NS460", f"'{path}' links to other files or objects ({g.name}/{key}); "
                              "nspec reads only the file itself")
            obj = g[key]
            if isinstance(obj, h5py.Group):
                stack.append(obj)
                continue
            if obj.external or obj.is_virtual:
                raise problem("NS460", f"dataset {obj.name} of '{path}' is stored outside the file")
            text = h5py.check_string_dtype(obj.dtype) is not None
            if not text and (obj.dtype.kind not in "biufS" or obj.dtype.hasobject):
                raise problem("NS460", f"dataset {obj.name} of '{path}' holds {obj.dtype} data, not numbers")
            n = math.prod(obj.shape or ())  # declared: the uncompressed size, whatever the file stores
            if n > MAX_TENSOR_VALUES:
                raise problem("NS460", f"dataset {obj.name} of '{path}' declares {n} values, over the limit")
            out[obj.name] = (n, max(int(obj.dtype.itemsize), 1) if not text else 64)
    return out


def declare_all(holding: Holding, datasets: dict[str, tuple[int, int]]) -> None:
    """Declare every dataset (what a reader that reads the whole file, as the nir package does, holds)."""
    for name, (n, size) in datasets.items():
        holding.declare(n, size, f"dataset {name}")

"""nspec: declarative neurorobotic systems compiled to cpu, torch and Loihi."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("nspec")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+unknown"


from .diagnostics import NSpecError  # noqa: E402
from .schema import LoadedSpec, load, loads  # noqa: E402

__all__ = ["NSpecError", "LoadedSpec", "load", "loads", "__version__"]

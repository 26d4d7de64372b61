"""The package version, from its one source: the package metadata (``pyproject.toml``).

Below the layers (like :mod:`geardyn._atomic`): every layer may import it, and none
needs the package itself for it.
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("geardyn")
except PackageNotFoundError:          # a source tree that was not installed
    __version__ = "0+unknown"

"""The installed distribution's version, in a module of its own.

``io`` and ``commands`` write it into their outputs; importing it from here keeps them off
the package's face (``pvreplay/__init__.py`` imports ``api.py``, three floors up).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    #: The installed distribution's version: ``pyproject.toml`` is its one source.
    __version__ = version("pvreplay")
except PackageNotFoundError:  # a source tree on sys.path without an install
    __version__ = "0+unknown"

"""pvreplay: replay UAV flights over PV arrays through the visual-servoing + NMPC pipeline.

The Python API (see the README's "Python API" section)::

    import pvreplay
    df = pvreplay.replay("flight.mcap", start=12.5, end=40)   # one row per frame
    model = pvreplay.identify(["flight.mcap"])                  # model.A, .B, .Q, .R, .save()
    tables = pvreplay.report(["out/flight"])                    # tables.across, .per_run, .runtime

Everything heavy is imported when a function is called, so ``import pvreplay`` stays fast.

``pvreplay.report`` is always the API function. The subpackage ``pvreplay/report/``
(statistics and plots) shares the name: importing it would normally rebind
``pvreplay.report`` to the module (Python sets a submodule as an attribute of its parent),
so this package keeps that one attribute (``_Package``). The subpackage stays reachable
as ``sys.modules["pvreplay.report"]`` and by ``from pvreplay.report import stats``; only
``import pvreplay.report as x`` gives the function (it reads the attribute).
"""

import sys
import types

from pvreplay.api import (
    Model,
    ReportTables,
    identify,
    load_config,
    read_frames,
    replay,
    report,
    sample,
)
from pvreplay.errors import (
    ConfigError,
    DecodeError,
    InputError,
    LogFormatError,
    MessageDefinitionError,
    PvreplayError,
    TopicError,
    UnsupportedEncodingError,
    WorkFailedError,
)
from pvreplay.version import __version__


class _Package(types.ModuleType):
    """This package's module: ``pvreplay.report`` stays the function when the subpackage loads."""

    def __setattr__(self, name: str, value: object) -> None:
        if name == "report" and isinstance(value, types.ModuleType):
            return  # the import system's binding of the subpackage: sys.modules has it
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = [
    "ConfigError",
    "DecodeError",
    "InputError",
    "LogFormatError",
    "MessageDefinitionError",
    "Model",
    "PvreplayError",
    "ReportTables",
    "TopicError",
    "UnsupportedEncodingError",
    "WorkFailedError",
    "__version__",
    "identify",
    "load_config",
    "read_frames",
    "replay",
    "report",
    "sample",
]

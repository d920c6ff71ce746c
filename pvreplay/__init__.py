"""pvreplay: replay UAV flights over PV arrays through the visual-servoing + NMPC pipeline.

The Python API (see the README's "Python API" section)::

    import pvreplay
    df = pvreplay.replay("flight.mcap", start=12.5, end=40)   # one row per frame
    model = pvreplay.identify(["flight.mcap"])                  # model.A, .B, .Q, .R, .save()
    tables = pvreplay.report(["out/flight"])                    # tables.across, .per_run, .runtime

Everything heavy is imported when a function is called, so ``import pvreplay`` stays fast.
"""

import pvreplay.report as _report_package
from pvreplay.api import (
    Model,
    ReportPackage,
    ReportTables,
    identify,
    load_config,
    read_frames,
    replay,
    sample,
)
from pvreplay.errors import PvreplayError
from pvreplay.version import __version__

# ``pvreplay.report`` is the subpackage of that name, which calls ``api.report`` (see ReportPackage).
_report_package.__class__ = ReportPackage
report = _report_package

__all__ = [
    "Model",
    "PvreplayError",
    "ReportTables",
    "__version__",
    "identify",
    "load_config",
    "read_frames",
    "replay",
    "report",
    "sample",
]

"""pvreplay: replay UAV flights over PV arrays through the visual-servoing + NMPC pipeline."""

__version__ = "0.1.0"

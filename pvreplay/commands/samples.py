"""Regenerate the bundled samples in ``data/samples`` from their committed TOML configs.

Run ``python -m pvreplay.commands.samples`` (``make samples``). The configs, the trajectory
CSV and the seed fully determine the bytes, so a regenerated sample is identical.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from pvreplay.commands.simulate import simulate
from pvreplay.settings.simulate import load_sim_config

SAMPLES_DIR = Path(__file__).resolve().parents[2] / "data" / "samples"
SAMPLES = ("manual", "inspection")


def main(argv: list[str] | None = None) -> int:
    """Write ``<name>.mcap`` beside each ``<name>.toml``; print sizes and the total."""
    # warnings as the CLI prints them (the inspection loop converts the 15 fps Kalman model to 30)
    logging.basicConfig(format="warning: %(message)s", level=logging.WARNING)
    folder = Path(argv[0]) if argv else SAMPLES_DIR
    total = 0
    for name in SAMPLES:
        cfg = load_sim_config(folder / f"{name}.toml")
        out = folder / f"{name}.mcap"
        res = simulate(cfg, out, "mcap", overwrite=True)
        size = out.stat().st_size
        total += size
        print(f"{out}: {res.frames} frames, {res.duration_s:.1f} s, {size / 1e6:.2f} MB")
    print(f"total {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

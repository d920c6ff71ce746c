"""``pvreplay reproduce`` under a second reading: the controller the authors flew (docs/authors-code.md).

The paper's experiments are flown again with the pipeline of the ``authors`` preset (their
servo node, Kalman node and NMPC node as published), and ``results.json`` gets
``authors.{w_selection,workspace,eight_flights}`` in the shape of the top-level keys. Kept
beside ``reproduce`` so the experiment definitions stay in one place: a reading only adds
``pipeline.*`` overrides to every flight and a prefix to its experiment's name.

What the authors' reading changes from the ``authors`` preset, and why:

* the extractor thresholds stay the simulator's (the preset's are for their real footage);
* ``features.d_desired_px`` is left unset, so their desired width ``d_panel_d`` (and the feature
  points' spacing, their ``pixel_factor``) is the array's width in pixels at each experiment's
  ``eta_zd``: their law has no height set-point, it holds an image width, and this is the
  width that means the experiment's height (their launch files fix 130 px or 300 px);
* ``servo.vx_max``, ``servo.K``, ``servo.W``, ``servo.eta_zd`` and ``servo.vz_feedback`` stay the
  experiment's, as in the paper's reading.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

#: The readings besides the paper's, and the ``pipeline.*`` overrides each adds to every flight.
READINGS: dict[str, dict[str, Any]] = {
    "authors": {
        "pipeline.kalman.model": "authors",
        "pipeline.kalman.noise": "authors",
        "pipeline.kalman.twist_rotation": "authors",
        "pipeline.kalman.prediction": "dmd",
        "pipeline.features.depth_mode": "constant",
        "pipeline.features.depth_constant_m": 1.0,
        "pipeline.servo.law": "authors",
        "pipeline.servo.jacobian": "authors",
        "pipeline.servo.lambda7": 0.0025,
        "pipeline.servo.rate_hz": 20.0,
        "pipeline.nmpc.formulation": "authors",
        "pipeline.nmpc.rate_hz": 30.0,
        "pipeline.nmpc.N": 11,
        "pipeline.nmpc.dt": (10.0 / 30.0) / 11.0,
        "pipeline.nmpc.Q": [1.1, 1.1, 1.0, 1.1],
        "pipeline.nmpc.R": [1.3 / 5.0] * 4,
        "pipeline.nmpc.u_max": [5.0] * 4,
        "pipeline.nmpc.x_min": [-float("inf")] * 8,
        "pipeline.nmpc.x_max": [float("inf")] * 8,
        "pipeline.nmpc.soft_state_bounds": False,
        "pipeline.nmpc.input_cost": "absolute",
        "pipeline.nmpc.ref_scale": 1.575,
    }
}
#: The experiments flown under every reading (the input-cost study is pvreplay's own).
EXPERIMENTS: tuple[str, ...] = ("w_selection", "workspace", "eight_flights")


def as_reading(specs: Sequence[Any], reading: str) -> list[Any]:
    """``specs`` (``reproduce.FlightSpec``) with the reading's overrides, experiments named ``reading/..``."""
    extra = READINGS[reading]
    return [
        dataclasses.replace(
            s, experiment=f"{reading}/{s.experiment}", overrides=(*s.overrides, *extra.items())
        )
        for s in specs
        if s.experiment in EXPERIMENTS
    ]


__all__ = ["EXPERIMENTS", "READINGS", "as_reading"]

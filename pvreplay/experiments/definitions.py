"""What the experiments fly: each flight as ``pvreplay simulate`` overrides, and one flight flown.

The paper's numbers (``PAPER``) and the flight lengths are declared here too (the settling bands in
``report.settling``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from pvreplay.experiments.readings import as_reading

#: Camera rate of every flight: the paper's (Sec. III, 30 fps). Not the simulator's default 15 fps:
#: there the servo's height loop (Table 2's k2 = 10) under the NMPC's ``rate`` input cost
#: limit-cycles by about +-0.17 m, while at 30 fps it decays (``tests/test_sim_closed_loop.py``).
FPS = 30
#: Index of X10 (the forward-speed damping) in X1..X19.
X10 = 9
PLANT_SCALES: tuple[float, ...] = (0.8, 1.25)
#: The workspace flights: (controller, name, ``servo.vz_feedback``). Both controllers with the
#: servo realised for the measured vertical speed (``measured``), and again with eq. 6 as
#: printed (``none``, the pipeline's default), whose lateral command counts on a climb the UAV
#: does not fly (clipped to u_max, or held at the NMPC's bound) and loses the array.
WORKSPACE_FLIGHTS: tuple[tuple[str, str, str], ...] = (
    ("vs", "vs", "measured"),
    ("vs-nmpc", "vs-nmpc", "measured"),
    ("vs", "vs/eq6", "none"),
    ("vs-nmpc", "vs-nmpc/eq6", "none"),
)

INPUT_COSTS: tuple[str, ...] = ("rate", "steady_state", "absolute")
#: The eight flights' starts: lateral offset (m, left > 0), yaw offset (deg), height (m).
EIGHT_STARTS: tuple[tuple[float, float, float], ...] = (
    (0.5, 10.0, 3.0),
    (-0.5, -10.0, 3.0),
    (0.3, -15.0, 2.6),
    (-0.3, 15.0, 3.4),
    (0.6, 0.0, 3.2),
    (-0.6, 5.0, 2.8),
    (0.0, 20.0, 3.0),
    (0.2, -5.0, 3.5),
)

#: The eight flights again under field conditions (``[disturbance]`` of simulate): MIL-HDBK-1797's
#: light Dryden turbulence over a mean wind of 2.8 m/s (across and along the array) and a
#: colour frame 50 ms old when the pipeline gets it (the order of the D435i's colour latency).
FIELD: dict[str, Any] = {
    "disturbance.wind_mps": [2.0, 2.0, 0.0],
    "disturbance.turbulence": "light",
    "disturbance.camera_latency_s": 0.05,
}

#: The paper's numbers, claim by claim (Sec. III-B, III-C, Table 3).
PAPER: dict[str, Any] = {
    "w_selection": {
        "settling_s": {"W_identity": 30.0, "W_paper": 7.0},
        "settling_vx_s": {"W_identity": 30.0, "W_paper": 7.0},
    },
    "workspace": {"z_max_bound_m": 4.5, "eta_zd_m": 5.0},
    "eight_flights": {"final_abs_r_max": 0.18, "final_abs_theta_max": 0.05, "note": "real flights"},
    "runtime_ms": {"extract": 13.9, "servo": 1.2, "nmpc": 3.0, "total": 18.1},
}


@dataclass(frozen=True, slots=True)
class Durations:
    """Flight lengths (s) and how many of the eight flights are flown."""

    w_selection: float
    workspace: float
    eight_flights: float
    input_cost: float
    n_eight: int


#: The full set is sized for 15 minutes on 2 cores at 30 fps: W = I needs the paper's ~30 s and
#: more; the other experiments settle within 10 s and keep a 5 s final window after that.
FULL = Durations(w_selection=40.0, workspace=12.0, eight_flights=20.0, input_cost=15.0, n_eight=8)
QUICK = Durations(w_selection=3.0, workspace=3.0, eight_flights=3.0, input_cost=1.0, n_eight=3)


@dataclass(frozen=True, slots=True)
class FlightSpec:
    """One flight: its experiment, its name there, and the ``pvreplay simulate`` overrides."""

    experiment: str
    name: str
    overrides: tuple[tuple[str, Any], ...]


def _base(duration_s: float, **flight: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "flight.mode": "closed-loop",
        "flight.fps": FPS,
        "flight.duration_s": duration_s,
        "flight.start_along_m": 3.0,
        "flight.lateral_offset_m": 0.5,
        "flight.yaw_offset_deg": 10.0,
    }
    base.update({f"flight.{k}": v for k, v in flight.items()})
    return base


def _spec(experiment: str, name: str, values: Mapping[str, Any]) -> FlightSpec:
    return FlightSpec(experiment, name, tuple(values.items()))


def flight_specs(
    quick: bool = False, has_input_cost: bool = True, reading: str = "paper"
) -> list[FlightSpec]:
    """Every flight of every experiment (``quick``: the shortened set) under ``reading``.

    ``paper`` as printed, or a reading of ``readings.READINGS`` (``authors``: their code),
    whose experiments are named ``<reading>/<experiment>``.
    """
    d = QUICK if quick else FULL
    specs: list[FlightSpec] = []
    for controller in ("vs-nmpc", "vs"):
        for w_name, w in (("W_identity", (1.0,) * 6), ("W_paper", (1.0, 1.0, 1.0, 50.0, 50.0, 1.0))):
            values = _base(d.w_selection, controller=controller)
            values.update(
                {"pipeline.servo.W": list(w), "pipeline.servo.vx_max": 1.0, "pipeline.servo.eta_zd": 3.0}
            )
            specs.append(_spec("w_selection", f"{controller}/{w_name}", values))
    for controller, name, feedback in WORKSPACE_FLIGHTS:
        values = _base(d.workspace, controller=controller, lateral_offset_m=0.3, yaw_offset_deg=5.0)
        values.update(
            {
                "pipeline.servo.eta_zd": 5.0,
                "pipeline.servo.vx_max": 1.0,
                "pipeline.servo.vz_feedback": feedback,
            }
        )
        specs.append(_spec("workspace", name, values))
    for n, (lateral, yaw, height) in enumerate(EIGHT_STARTS[: d.n_eight], start=1):
        values = _base(
            d.eight_flights,
            controller="vs-nmpc",
            lateral_offset_m=lateral,
            yaw_offset_deg=yaw,
            height_over_array_m=height,
        )
        values.update(
            {
                "seed": n,
                "pipeline.servo.vx_max": 0.5,
                "pipeline.servo.eta_zd": 3.0,
                "pipeline.servo.K": [300.0, 0.8],
            }
        )
        specs.append(_spec("eight_flights", str(n), values))
        specs.append(_spec("eight_flights_field", str(n), {**values, **FIELD}))
    if has_input_cost:
        for cost in INPUT_COSTS:
            for scale in (1.0, *PLANT_SCALES):
                values = _base(d.input_cost, controller="vs-nmpc")
                factors = [1.0] * 19
                factors[X10] = scale
                values.update(
                    {
                        "pipeline.nmpc.input_cost": cost,
                        "pipeline.servo.vx_max": 1.0,
                        "flight.dynamics_scale": factors,
                    }
                )
                specs.append(_spec("input_cost", f"{cost}/{plant_name(scale)}", values))
    return specs if reading == "paper" else as_reading(specs, reading)


def plant_name(scale: float) -> str:
    return "nominal" if scale == 1.0 else f"X10x{scale:g}"


def input_cost_available() -> bool:
    """Whether this pipeline has ``nmpc.input_cost`` (the ``input_cost`` experiment needs it)."""
    from pvreplay.settings.pipeline import NmpcConfig

    return any(f.name == "input_cost" for f in dataclasses.fields(NmpcConfig))


@lru_cache(maxsize=4)
def seeded_scene(scene_cfg: Any, seed: int) -> Any:
    """Scenes are rebuilt only per seed (textures take a second or two)."""
    from pvreplay.sim.scene import build_scene

    return build_scene(scene_cfg, seed)


def fly_spec(spec: FlightSpec) -> Any:
    """Fly one spec in this process; returns its ``LoopFlight`` (module level so it pickles)."""
    from pvreplay.settings.simulate import load_sim_config
    from pvreplay.sim.engine import fly

    cfg = load_sim_config(None, dict(spec.overrides))
    return fly(cfg, seeded_scene(cfg.scene, cfg.seed))

"""Does the authors' reference scale (1.575) make up their absolute input cost's shortfall?

Their NMPC (``--preset authors``: S_UAV_simple_acados.py's cost, 30 Hz) flies pvreplay's model
of their UAV (their ``chi``) for 10 s towards a servo command of 0.5 on one axis at a time
(u, v, w in m/s, r in rad/s), from far below their height barrier, with the reference scaled
by 1 and by 1.575 (S_UAV_simple_acados.py:586-590). Printed: the settled velocity over the
servo command per axis (docs/authors-code.md).

    .venv/bin/python benchmarks/bench_authors_scale.py
"""

from __future__ import annotations

import numpy as np

from pvreplay.pipeline.dynamics import rk4_step
from pvreplay.pipeline.nmpc import RtiNmpc
from pvreplay.settings.pipeline import load_config

RATE_HZ = 30.0
SECONDS = 10.0
COMMAND = 0.5


def settled_ratios(scale: float) -> list[float]:
    """Settled velocity / servo command per axis (u, v, w, r)."""
    p = load_config(preset="authors").nmpc.params()
    out = []
    for axis in range(4):
        cmd = np.zeros(4)
        cmd[axis] = COMMAND
        nmpc = RtiNmpc(p)
        x = np.array([0.0, 0.0, -100.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # the barrier at 4.3 m is 0 here
        for _ in range(round(SECONDS * RATE_HZ)):
            u0 = nmpc.solve(x, scale * cmd).u0
            x = rk4_step(x, u0, 1.0 / RATE_HZ, p.dynamics, substeps=4)
        out.append(float(x[4 + axis]) / COMMAND)
    return out


def main() -> None:
    for scale in (1.0, 1.575):
        ratios = " ".join(f"{v:.3f}" for v in settled_ratios(scale))
        print(f"scale {scale}: settled / command (u, v, w, r): {ratios}")


if __name__ == "__main__":
    main()

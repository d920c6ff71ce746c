"""Pipeline benchmark: per-stage time per frame, each stage beside its baseline, in one process.

Frames come from the bundled inspection sample (``data/samples/inspection.mcap``) or, when it
is absent, from a short flight simulated with ``pvreplay.sim`` into a temporary folder. They
are decoded once and held in memory, so no stage is timed with decoding in it:

* ``extract_ms``: the ``fast`` and the ``reference`` extractor on the same frames, alternately,
  and ``fit_ms``: each ``extract.line_fit`` option (both edges) on the fast extractor's points;
* ``kalman_ms``, ``servo_ms``, ``total_ms``: the stage columns of ``ReplayPipeline`` (fast + RTI,
  the default ``kalman.prediction``) over the frames with lines (``servo`` = features, depth
  along the centre line, ``J`` and the law; ``servo_law_ms`` is the law alone on the same inputs);
* ``kalman_ms_by_prediction``: the filter stage for both lines under each ``kalman.prediction``
  (``dmd``, ``interaction``), two pipelines fed the same extraction of each frame, alternately
  in blocks;
* ``nmpc_ms``: the RTI and the IPOPT solver fed the same sequence of (x0, nu_c) the pipeline
  produced, alternately, each with its own warm start shifted by the frame interval the
  pipeline passed (``dt_since_last``), as in a replay;
* ``baseline_total_ms``: the whole pipeline with the ``reference`` extractor and IPOPT (the
  paper's path), stepped on each frame right after the ``fast`` + RTI one, and
  ``total_ratio`` = baseline / ``total_ms``.

Every baseline is measured interleaved with what it is compared to, in blocks of ``--block``
consecutive frames (calls): a block through the new path, then the same block through its
baseline, each side with its own state (filter, warm start) over every frame in order. A
block is short (10 frames: ~25 ms new, ~250 ms baseline), so a shared machine whose load
changes during the run still gives fair ratios; and each side runs its frames back to back
as a replay does, instead of finding its buffers evicted from the caches by the other's
working set before every frame (stepping the two frame by frame added ~0.5 ms to the fast
extractor's 1.3 ms on the 2-core machine).

All numbers are medians in milliseconds after ``--warmup`` frames; ``ratio`` is baseline / new.

    python benchmarks/bench_pipeline.py --json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "samples" / "inspection.mcap"


def load_frames(log: Path, limit: int) -> list[Any]:
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.settings.pipeline import load_config

    cfg = load_config()
    frames = []
    with FrameSource(log, cfg.read_options(), cfg.camera.intrinsics()) as src:
        for f in src:
            if f.color is not None:
                frames.append(f)
            if len(frames) >= limit:
                break
    return frames


def simulated_log(folder: Path, seconds: float) -> Path:
    from pvreplay.commands.simulate import simulate
    from pvreplay.settings.simulate import load_sim_config

    path = folder / "bench_flight.mcap"
    simulate(load_sim_config(None, {"flight.duration_s": seconds}), path, "mcap", overwrite=True)
    return path


def _median(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def _blocks(n: int, size: int) -> list[range]:
    """``range(n)`` cut into consecutive blocks of ``size`` (the last may be shorter)."""
    size = max(1, size)
    return [range(a, min(a + size, n)) for a in range(0, n, size)]


def bench_extract(frames: list[Any], cfg: Any, warmup: int, block: int = 10) -> dict[str, Any]:
    from pvreplay.pipeline.extract import make_extractor
    from pvreplay.pipeline.extract_fit import FITS, fit_huber_pair

    params = cfg.extract.params()
    impls = {name: make_extractor(name, params) for name in ("fast", "reference")}
    times: dict[str, list[float]] = {name: [] for name in impls}
    fits: dict[str, list[float]] = {name: [] for name in FITS}
    pair = {name: (lambda a, b, f=fit: (f(a, 0.01, 0.01), f(b, 0.01, 0.01))) for name, fit in FITS.items()}
    pair["huber"] = fit_huber_pair  # as the fast extractor calls it
    points: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for ks in _blocks(len(frames), block):
        for name, ex in impls.items():
            for k in ks:
                f = frames[k]
                depth = f.depth.depth_mm if f.depth is not None else None
                t0 = time.perf_counter_ns()
                got = ex(f.color.image, depth)
                dt = (time.perf_counter_ns() - t0) / 1e6
                if k >= warmup:
                    times[name].append(dt)
                if name == "fast":
                    points[k] = (got.left_points, got.right_points)
        for name, fit_pair in pair.items():
            for k in ks:
                t0 = time.perf_counter_ns()
                fit_pair(*points[k])
                if k >= warmup:
                    fits[name].append((time.perf_counter_ns() - t0) / 1e6)
    fast, ref = _median(times["fast"]), _median(times["reference"])
    return {
        "fast": fast,
        "reference": ref,
        "ratio": ref / fast,
        "line_fit": params.line_fit,
        "fit_ms": {name: _median(v) for name, v in fits.items()},
    }


def bench_pipeline(
    frames: list[Any], cfg: Any, warmup: int, block: int = 10
) -> tuple[dict[str, float], list[Any]]:
    """Stage medians of the whole pipeline, and the NMPC inputs it produced (for the solver duel).

    The baseline pipeline (``reference`` + IPOPT) steps on each block of frames right after
    it, so a change of the machine's load during the run affects both sides of
    ``total_ratio`` alike.
    """
    from pvreplay.pipeline.features import task_jacobian
    from pvreplay.pipeline.replay import ReplayPipeline
    from pvreplay.pipeline.servo import servo_law
    from pvreplay.settings.pipeline import load_config

    class Recorder:
        """Wraps the RTI solver to keep each (x0, nu_c) it is asked to solve."""

        def __init__(self, inner: Any) -> None:
            self.inner, self.params, self.calls = inner, inner.params, []

        def solve(self, x0: np.ndarray, nu_c: np.ndarray, **kwargs: Any) -> Any:
            self.calls.append((np.array(x0), np.array(nu_c), kwargs.get("dt_since_last")))
            return self.inner.solve(x0, nu_c, **kwargs)

        def forget_input(self) -> None:
            self.inner.forget_input()

        def reset(self) -> None:
            self.inner.reset()

    from pvreplay.pipeline.nmpc import RtiNmpc

    rec = Recorder(RtiNmpc(cfg.nmpc.params()))
    pipe = ReplayPipeline(cfg, cfg.camera.intrinsics(), solver=rec)
    base_cfg = load_config(overrides={"extract.impl": "reference", "nmpc.solver": "ipopt"})
    base = ReplayPipeline(base_cfg, base_cfg.camera.intrinsics())
    cols: dict[str, list[float]] = {"kalman": [], "servo": [], "total": [], "servo_law": [], "baseline": []}
    statuses: dict[str, int] = {}
    servo_params = cfg.servo.params()
    stepped: list[tuple[int, Any, Any, Any]] = []
    for ks in _blocks(len(frames), block):
        for k in ks:
            # keep the features, not the step's detail: holding every frame's masks would
            # make each step allocate fresh pages (page faults a replay does not have)
            row, detail = pipe.step_detailed(frames[k])
            stepped.append((k, row, detail.features, detail.camera))
            del detail
        for k in ks:
            base_row, base_detail = base.step_detailed(frames[k])
            if k >= warmup and base_detail.features is not None:
                cols["baseline"].append(base_row.t_total_ms)
    for k, row, feats, camera in stepped:
        statuses[row.status] = statuses.get(row.status, 0) + 1
        if k < warmup or feats is None:
            continue
        cols["kalman"].append(row.t_kalman_ms)
        cols["servo"].append(row.t_servo_ms)
        cols["total"].append(row.t_total_ms)
        J = task_jacobian(np.array(feats.zeta1), np.array(feats.zeta2), row.depth_m, camera, pipe.ext)
        xi = np.array(feats.xi_tilde)
        t0 = time.perf_counter_ns()
        servo_law(J, xi, row.eta_z, servo_params)
        cols["servo_law"].append((time.perf_counter_ns() - t0) / 1e6)
    out = {name: _median(v) for name, v in cols.items()}
    out["frames_with_lines"] = float(len(cols["total"]))
    return out | {"statuses": statuses}, rec.calls  # type: ignore[return-value]


def bench_kalman(frames: list[Any], warmup: int, block: int = 10) -> dict[str, float]:
    """``t_kalman_ms`` medians per ``kalman.prediction``, on the same extraction of every frame."""
    from pvreplay.pipeline.nmpc import RtiNmpc
    from pvreplay.pipeline.replay import ReplayPipeline
    from pvreplay.settings.pipeline import load_config

    pipes = {}
    for name in ("dmd", "interaction"):
        cfg = load_config(overrides={"kalman.prediction": name})
        pipes[name] = ReplayPipeline(cfg, cfg.camera.intrinsics(), solver=RtiNmpc(cfg.nmpc.params()))
    first = next(iter(pipes.values()))
    times: dict[str, list[float]] = {name: [] for name in pipes}
    for ks in _blocks(len(frames), block):
        shared = {k: first.extract(frames[k]) for k in ks}
        for name, pipe in pipes.items():
            for k in ks:
                row, detail = pipe.step_detailed(frames[k], extracted=shared[k])
                if k >= warmup and detail.features is not None:
                    times[name].append(row.t_kalman_ms)
                del detail
    return {name: _median(v) for name, v in times.items()}


def bench_nmpc(calls: list[Any], cfg: Any, warmup: int, block: int = 10) -> dict[str, float]:
    from pvreplay.pipeline.nmpc import NMPC_SOLVERS

    out: dict[str, float] = {}
    names = ("rti", "ipopt")
    solvers = {name: NMPC_SOLVERS[name](cfg.nmpc.params()) for name in names}
    times: dict[str, list[float]] = {name: [] for name in names}
    fails = dict.fromkeys(names, 0)
    for ks in _blocks(len(calls), block):  # alternately, each solver with its own warm start
        for name, solver in solvers.items():
            for k in ks:
                x0, nu_c, since = calls[k]
                t0 = time.perf_counter_ns()
                res = solver.solve(x0, nu_c, dt_since_last=since)  # shifted as in the replay
                dt = (time.perf_counter_ns() - t0) / 1e6
                fails[name] += res.status != "ok"
                if k >= warmup:
                    times[name].append(dt)
    for name in names:
        out[name] = _median(times[name])
        out[f"{name}_fails"] = float(fails[name])
    out["ratio"] = out["ipopt"] / out["rti"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--log", type=Path, default=None, help="a log to use instead of the sample")
    ap.add_argument("--frames", type=int, default=150, help="frames to use at most")
    ap.add_argument("--warmup", type=int, default=5, help="first frames not timed")
    ap.add_argument("--block", type=int, default=10, help="frames per block of each side (1: frame by frame)")
    ap.add_argument("--sim-seconds", type=float, default=6.0, help="simulated flight when there is no sample")
    args = ap.parse_args(argv)

    from pvreplay.settings.pipeline import load_config

    cfg = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        if args.log is not None:
            log, source = args.log, str(args.log)
        elif SAMPLE.exists():
            log, source = SAMPLE, str(SAMPLE.relative_to(REPO))
        else:
            log = simulated_log(Path(tmp), args.sim_seconds)
            source = f"simulated {args.sim_seconds:g} s flight (no bundled sample)"
        frames = load_frames(log, args.frames)
    if len(frames) <= args.warmup:
        print(f"error: only {len(frames)} decodable frames in {source}", file=sys.stderr)
        return 1
    extract = bench_extract(frames, cfg, args.warmup, args.block)
    pipe, calls = bench_pipeline(frames, cfg, args.warmup, args.block)
    kalman = bench_kalman(frames, args.warmup, args.block)
    nmpc = bench_nmpc(calls, cfg, args.warmup, args.block)
    baseline = pipe["baseline"]
    result = {
        "extract_ms": extract,
        "kalman_ms": pipe["kalman"],
        "kalman_prediction": cfg.kalman.prediction,
        "kalman_ms_by_prediction": kalman,
        "servo_ms": pipe["servo"],
        "servo_law_ms": pipe["servo_law"],
        "nmpc_ms": {"rti": nmpc["rti"], "ipopt": nmpc["ipopt"], "ratio": nmpc["ratio"]},
        "total_ms": pipe["total"],
        "baseline_total_ms": baseline,
        "total_ratio": baseline / pipe["total"],
        "frames": len(frames),
        "frames_with_lines": int(pipe["frames_with_lines"]),
        "statuses": pipe["statuses"],
        "nmpc_fails": {"rti": int(nmpc["rti_fails"]), "ipopt": int(nmpc["ipopt_fails"])},
        "source": source,
        "block": args.block,
        "paper_ms": {"extraction": 13.9, "servo": 1.2, "nmpc": 3.0, "total": 18.1},
    }
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"frames: {len(frames)} from {source}")
        e = result["extract_ms"]
        print(f"extract  fast {e['fast']:.3f} ms  reference {e['reference']:.3f} ms  ratio {e['ratio']:.1f}x")
        fit = "  ".join(f"{k} {v:.3f} ms" for k, v in e["fit_ms"].items())
        print(f"  fits (both edges, fast uses {e['line_fit']}): {fit}")
        by = "  ".join(f"{k} {v:.3f} ms" for k, v in kalman.items())
        print(f"kalman   {result['kalman_ms']:.3f} ms ({cfg.kalman.prediction}; both lines: {by})")
        print(f"servo    {result['servo_ms']:.3f} ms  (law alone {result['servo_law_ms']:.4f} ms)")
        n = result["nmpc_ms"]
        print(f"nmpc     rti {n['rti']:.3f} ms  ipopt {n['ipopt']:.3f} ms  ratio {n['ratio']:.1f}x")
        print(f"total    {result['total_ms']:.3f} ms (without decoding)")
        base, ratio = result["baseline_total_ms"], result["total_ratio"]
        print(f"baseline {base:.3f} ms (reference + IPOPT)  ratio {ratio:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

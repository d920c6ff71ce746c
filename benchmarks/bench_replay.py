"""End-to-end benchmark of ``pvreplay run``: wall time, throughput, peak memory, ``--workers``.

Every figure is one fresh process running the CLI as a user would (decode, sync, pipeline,
CSV, summary, plots), and each stands beside a baseline measured in the same run:

* ``fixed_cost_s``: wall time of ``pvreplay run`` on the bundled 150-frame sample (median of
  ``--repeat``), beside ``python -c pass`` and the import of numpy, cv2 and casadi alone
  (the floor no run can go under) and the target of issue 11 (2.0 s);
* ``fps.ros1_raw`` / ``fps.mcap_compressed``: frames per second of ``pvreplay run`` over a
  simulated ``--seconds`` s, 30 fps flight (raw images in a ROS 1 bag; JPEG colour and PNG
  depth in MCAP), beside ``read_fps``, the frames per second of reading and decoding the same
  log alone (``FrameSource``, no pipeline): the ceiling of the whole run;
* ``fps.dji_native``: the same ``--seconds`` s flight as ``fps.ros1_raw`` (its raw images byte
  for byte) with DJI Onboard-SDK-ROS 3.x's own topics instead of the authors' bridge (attitude
  and IMU at 100 Hz, velocity, local position and a headerless height at 50 Hz, the generic
  Joy setpoint), so its odometry is assembled from five topics (``io.stream.assemble``);
  ``cost`` is ``1 - fps / bridge_fps`` (target <= 0.05), both the best of ``--repeat`` runs
  alternated with the bridge layout, ``cpu_cost`` the same from the processes' CPU seconds
  (medians; what a loaded machine disturbs least), and ``rss_mb`` its peak memory;
* ``rss_mb.s10`` / ``rss_mb.s60``: peak resident memory of the main process of ``pvreplay
  run`` over a 10 s and a ``--seconds`` s MCAP flight, and their ratio (flat: <= 1.1);
* ``workers_speedup``: wall time of ``pvreplay run`` over 4 ``--workers-seconds`` s MCAP
  flights serially (``--workers 1``) divided by the time with ``--workers 2``.

Simulated logs are cached in ``$TMPDIR/pvreplay_bench`` (``--cache``) across runs, and
pvreplay's bytecode is written before anything is timed (``precompile``).

    python benchmarks/bench_replay.py --json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "samples" / "inspection.mcap"
PY = sys.executable
MARK = "@@bench@@"

#: Runs the CLI in this process and reports its wall time and peak RSS on the last line.
_RUN = """
import json, resource, sys, time
t0 = time.perf_counter()
from pvreplay.cli import main
sys.argv = ["pvreplay", *sys.argv[1:]]
code = 0
try:
    main()
except SystemExit as exc:
    code = exc.code or 0
usage = resource.getrusage(resource.RUSAGE_SELF)
print("{mark}" + json.dumps({{"wall_s": time.perf_counter() - t0, "code": code,
    "rss_mb": usage.ru_maxrss / 1024, "cpu_s": usage.ru_utime + usage.ru_stime}}))
"""

#: Reads and decodes every frame of a log (no pipeline): the throughput ceiling.
_READ = """
import json, sys, time
t0 = time.perf_counter()
from pvreplay.io.stream.frames import FrameSource
from pvreplay.settings.pipeline import load_config
cfg = load_config()
n = 0
t1 = time.perf_counter()
with FrameSource(sys.argv[1], cfg.read_options(), cfg.camera.intrinsics()) as src:
    for frame in src:
        n += 1
print("{mark}" + json.dumps({{"frames": n, "s": time.perf_counter() - t1}}))
"""


def _child(code: str, *args: str) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [PY, "-c", code.format(mark=MARK), *args],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
    )
    lines = [line for line in out.stdout.splitlines() if line.startswith(MARK)]
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"{args}: exit {out.returncode}: {out.stderr[-800:]}")
    result: dict[str, Any] = json.loads(lines[-1][len(MARK) :])
    if result.get("code", 0) != 0:
        raise RuntimeError(f"{args}: pvreplay exited {result['code']}: {out.stderr[-800:]}")
    return result


def _wall(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        argv, check=True, capture_output=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}
    )
    return time.perf_counter() - t0


def run_cli(*args: str) -> dict[str, Any]:
    """``pvreplay ARGS`` in a fresh process: its wall time (including the interpreter) and peak RSS."""
    t0 = time.perf_counter()
    result = _child(_RUN, *args)
    result["process_s"] = time.perf_counter() - t0
    return result


def simulated(cache: Path, fmt: str, seconds: float) -> Path:
    """A cached simulated 30 fps flight: ``ros1`` with raw images or ``mcap`` compressed."""
    suffix, images = {"ros1": ("bag", "--raw"), "mcap": ("mcap", "--compress")}[fmt]
    path = cache / f"sim_{fmt}_{seconds:g}s.{suffix}"
    if not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        argv = ["simulate", "--format", fmt, images, "--duration", f"{seconds:g}", "--fps", "30"]
        _child(_RUN, *argv, "--out", str(path), "--force")
    return path


def dji_native(cache: Path, seconds: float) -> Path:
    """The cached ros1 flight of ``simulated`` with DJI's native topics (``tests/platform_logs``)."""
    path = cache / f"sim_dji_native_{seconds:g}s_lz4.bag"
    if not path.exists():
        sys.path.insert(0, str(REPO))
        from tests.platform_logs import read_sample, write_platform

        # lz4 chunks, as simulate writes its ROS 1 bags: only the topics differ
        write_platform(read_sample(simulated(cache, "ros1", seconds)), "dji_osdk3", path)
    return path


def precompile() -> str:
    """Write pvreplay's bytecode before timing: the runs then cost what an installed pvreplay costs.

    pip compiles a wheel's modules when it installs them, and an interpreter writes the
    bytecode of an editable checkout on its first import, except where the environment says
    not to (``PYTHONDONTWRITEBYTECODE``, set on some CI machines): there every run would
    compile pvreplay's sources again (about 0.2 s of the fixed cost on the 2-core machine).
    """
    import compileall

    ok = compileall.compile_dir(REPO / "pvreplay", quiet=1)
    return "precompiled" if ok else "compile failed (timed from source)"


def bench_fixed(out: Path, repeat: int) -> dict[str, Any]:
    runs = [run_cli("run", str(SAMPLE), "--out", str(out), "--force")["process_s"] for _ in range(repeat)]
    bare = statistics.median(_wall([PY, "-c", "pass"]) for _ in range(repeat))
    imports = statistics.median(_wall([PY, "-c", "import numpy, cv2, casadi"]) for _ in range(repeat))
    return {
        "fixed_cost_s": statistics.median(runs),
        "runs_s": runs,
        "python_s": bare,
        "imports_s": imports,
        "target_s": 2.0,
    }


def bench_fps(log: Path, out: Path) -> dict[str, Any]:
    read = _child(_READ, str(log))
    run = run_cli("run", str(log), "--out", str(out), "--force")
    if run["code"]:
        raise RuntimeError(f"pvreplay run {log} exited {run['code']}")
    frames = int(read["frames"])
    return {
        "fps": frames / run["process_s"],
        "read_fps": frames / read["s"],
        "frames": frames,
        "wall_s": run["process_s"],
        "cpu_s": run["cpu_s"],
        "rss_mb": run["rss_mb"],
    }


def bench_workers(logs: list[Path], out: Path) -> dict[str, Any]:
    args = ["run", *map(str, logs), "--force"]
    serial = run_cli(*args, "--out", str(out / "serial"), "--workers", "1")["process_s"]
    parallel = run_cli(*args, "--out", str(out / "parallel"), "--workers", "2")["process_s"]
    return {"workers_speedup": serial / parallel, "serial_s": serial, "workers2_s": parallel, "target": 1.7}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the long flights (s)")
    ap.add_argument("--workers-seconds", type=float, default=60.0, help="length of each --workers flight (s)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the fixed-cost measurement")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "pvreplay_bench")
    ap.add_argument("--skip", nargs="*", default=[], choices=["fixed", "fps", "rss", "workers"])
    args = ap.parse_args(argv)
    result: dict[str, Any] = {"bytecode": precompile()}
    with tempfile.TemporaryDirectory(prefix="bench_replay_") as tmp:
        out = Path(tmp)
        if "fixed" not in args.skip:
            result["fixed_cost"] = bench_fixed(out / "fixed", args.repeat)
            result["fixed_cost_s"] = result["fixed_cost"]["fixed_cost_s"]
        if "fps" not in args.skip:
            fps = {}
            for key, fmt, target in (("ros1_raw", "ros1", 200.0), ("mcap_compressed", "mcap", 120.0)):
                fps[key] = {
                    **bench_fps(simulated(args.cache, fmt, args.seconds), out / key),
                    "target": target,
                }
            # alternated with the bridge layout, best of --repeat each: on a shared machine the
            # load moves more between two runs than the assembly costs
            native_log, bridge_log = (
                dji_native(args.cache, args.seconds),
                simulated(args.cache, "ros1", args.seconds),
            )
            natives, bridges = [], []
            for _ in range(max(1, args.repeat)):
                natives.append(bench_fps(native_log, out / "dji_native"))
                bridges.append(bench_fps(bridge_log, out / "ros1_pair"))
            native = max(natives, key=lambda r: r["fps"])
            native["bridge_fps"] = max(r["fps"] for r in bridges)
            native["runs_fps"] = [r["fps"] for r in natives]
            native["bridge_runs_fps"] = [r["fps"] for r in bridges]
            native["cost"] = 1.0 - native["fps"] / native["bridge_fps"]
            # CPU seconds of the whole process (all threads): what the load of a shared machine
            # disturbs least; the median of each side
            native["cpu_s"] = statistics.median(r["cpu_s"] for r in natives)
            native["bridge_cpu_s"] = statistics.median(r["cpu_s"] for r in bridges)
            native["cpu_cost"] = native["cpu_s"] / native["bridge_cpu_s"] - 1.0
            native["target_cost"] = 0.05
            native["target"] = 0.95 * fps["ros1_raw"]["fps"]
            fps["dji_native"] = native
            result["fps"] = fps
        if "rss" not in args.skip:
            s10 = bench_fps(simulated(args.cache, "mcap", 10.0), out / "s10")["rss_mb"]
            long = result.get("fps", {}).get("mcap_compressed")
            s60 = (
                long["rss_mb"]
                if long
                else bench_fps(simulated(args.cache, "mcap", args.seconds), out / "s60")["rss_mb"]
            )
            result["rss_mb"] = {"s10": s10, "s60": s60, "ratio": s60 / s10, "target_ratio": 1.1}
        if "workers" not in args.skip:
            log = simulated(args.cache, "mcap", args.workers_seconds)
            links = []
            for name in "abcd":  # four logs with their own stems (output folders)
                link = out / "logs" / f"flight_{name}{log.suffix}"
                link.parent.mkdir(parents=True, exist_ok=True)
                link.symlink_to(log)
                links.append(link)
            result["workers"] = bench_workers(links, out / "workers")
            result["workers_speedup"] = result["workers"]["workers_speedup"]
    result["cpus"] = os.cpu_count()
    result["load_avg"] = os.getloadavg()
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        _print(result)
    return 0


def _print(r: dict[str, Any]) -> None:
    if "fixed_cost" in r:
        f = r["fixed_cost"]
        print(
            f"fixed cost   {f['fixed_cost_s']:.2f} s (target {f['target_s']} s;"
            f" python alone {f['python_s']:.2f} s, numpy+cv2+casadi import {f['imports_s']:.2f} s)"
        )
    for key, v in r.get("fps", {}).items():
        print(
            f"fps {key:16s} {v['fps']:.0f} frames/s (target {v['target']:.0f};"
            f" reading alone {v['read_fps']:.0f}, {v['frames']} frames)"
        )
    if "rss_mb" in r:
        m = r["rss_mb"]
        print(
            f"peak RSS     10 s {m['s10']:.0f} MB, long {m['s60']:.0f} MB,"
            f" ratio {m['ratio']:.2f} (target <= 1.1)"
        )
    if "workers" in r:
        w = r["workers"]
        print(
            f"--workers 2  {w['workers_speedup']:.2f}x (serial {w['serial_s']:.1f} s,"
            f" 2 workers {w['workers2_s']:.1f} s; target 1.7x)"
        )
    print(f"load average {r['load_avg'][0]:.1f} on {r['cpus']} CPUs")


if __name__ == "__main__":
    sys.exit(main())

"""The Python API: what a notebook calls instead of the CLI, returning objects, writing nothing.

Each function wraps the ``pvreplay.commands`` function the CLI calls, so a notebook and
``pvreplay run``/``identify``/``report`` compute the same numbers; files are written only
where an ``out`` argument asks for them (``replay(..., out=...)``, ``Model.save``,
``ReportTables.save``).
"""

from __future__ import annotations

import functools
import re
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from pvreplay.commands.report import ReportOptions
    from pvreplay.pipeline.kalman import LinearModel
    from pvreplay.records import Frame
    from pvreplay.settings.pipeline import Config

#: A time bound: seconds from the log's start (``12.5``), or absolute (``"@1700000012.5"``,
#: ISO 8601 text such as ``"2023-11-14T22:13:32.5Z"``, a ``datetime``); see ``io.stream.timerange``.
TimeBound = float | int | str | Any
_F = TypeVar("_F", bound=Any)

#: CLI flags whose API keyword is not the flag's own name with ``_`` for ``-``.
_KEYWORDS = {
    "grid": "grid_s",
    "grid-s": "grid_s",
    "final-window": "final_window_s",
    "valid": "valid_statuses",
    "model": "kalman__model",
    "nmpc": "nmpc__solver",
    "extractor": "extract__impl",
    "no-crc": "sync__validate_crcs=False",
    **{f"{role}-topic": f"topics['{role}']" for role in ("color", "depth", "odom", "cmd")},
    "info-topic": "topics['camera_info']",
}


def _keyword(match: re.Match[str]) -> str:
    flag, values = match.group(1), match.group(2)
    name = _KEYWORDS.get(flag, flag.replace("-", "_"))
    if values:  # "--inputs vx,vy" -> inputs=("vx", "vy")
        items = [repr(v) for v in values.strip().split(",")]
        return f"{name}=({', '.join(items)}{',' if len(items) == 1 else ''})"
    return name if name.endswith(("]", "False")) else f"{name}="


@contextmanager
def _api_errors() -> Iterator[None]:
    """Errors in the API's words: a CLI flag (``--preset``) becomes its keyword (``preset=``).

    The commands' checks are shared with the CLI and name its flags; a notebook has none.
    """
    from pvreplay.errors import PvreplayError

    try:
        yield
    except PvreplayError as exc:
        pattern = re.compile(r"(?<![\w-])--([a-z][a-z0-9-]*)((?:\s[a-z]+(?:,[a-z]+)+))?")
        exc.message = pattern.sub(_keyword, exc.message)
        exc.hint = None if exc.hint is None else pattern.sub(_keyword, exc.hint)
        exc.args = (exc.line(),)
        raise


def _in_api_words(function: _F) -> _F:
    """``function`` with its errors in the API's words (``_api_errors``)."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with _api_errors():
            return function(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


@_in_api_words
def load_config(
    config: str | Path | Config | None = None,
    *,
    preset: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Config:
    """A pipeline ``Config`` from a TOML path, an existing ``Config`` or the defaults, plus overrides.

    ``overrides`` keys are dotted configuration keys (``"nmpc.solver"``); ``nmpc__solver``
    (a double underscore for the dot) is accepted too, so they can be keyword arguments.
    """
    from pvreplay.settings.pipeline import Config as ConfigClass
    from pvreplay.settings.pipeline import from_mapping
    from pvreplay.settings.pipeline import load_config as load

    dotted = {k.replace("__", "."): v for k, v in (overrides or {}).items()}
    if isinstance(config, ConfigClass):
        return from_mapping(config.to_mapping(), preset=preset, overrides=dotted, where=config.source)
    return load(config, preset=preset, overrides=dotted)


def _range_options(config: Config, topics: Mapping[str, str | None] | None, start: Any, end: Any) -> Any:
    import dataclasses

    from pvreplay.io.stream.timerange import TimeRange

    options = config.read_options(topics)
    return dataclasses.replace(options, time_range=TimeRange.of(start, end))


def read_frames(
    log: str | Path,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    *,
    config: str | Path | Config | None = None,
    topics: Mapping[str, str | None] | None = None,
) -> Iterator[Frame]:
    """Stream the synchronised frames of ``log`` (``records.Frame``: color, depth, odometry, command).

    ``start``/``end`` keep the frames whose color message was logged inside the range
    (inclusive); the reader seeks there instead of decoding the flight before it.
    ``topics`` overrides the automatic topic choice per role (``color``, ``depth``, ``odom``,
    ``camera_info``, ``cmd``). The log is closed when the iterator is exhausted or closed.
    """
    from pvreplay.io.stream.frames import FrameSource

    with _api_errors():
        cfg = load_config(config)
        with FrameSource(log, _range_options(cfg, topics, start, end), cfg.camera.intrinsics()) as source:
            yield from source


@_in_api_words
def replay(
    log: str | Path,
    config: str | Path | Config | None = None,
    *,
    preset: str | None = None,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    topics: Mapping[str, str | None] | None = None,
    out: str | Path | None = None,
    force: bool = False,
    **overrides: Any,
) -> pd.DataFrame:
    """Replay one log through the pipeline and return one row per frame (the ``frames.csv`` columns).

    Args:
        log: any log ``pvreplay info`` reads.
        config: a TOML file, a ``Config`` (``pvreplay.load_config``) or None (defaults).
        preset: ``real`` or ``sim``, as ``--preset``.
        start, end: the time range (see ``read_frames``).
        topics: topic overrides per role.
        out: when given, also write the ``pvreplay run`` folder, as ``--out`` does: ``out`` is
            the output root and the run folder is ``out/<log stem>/`` (``frames.csv``,
            ``summary.json``, ``plots/``; its path is ``df.attrs["run_dir"]``); nothing is
            written otherwise.
        force: replace an existing run folder.
        **overrides: configuration keys, ``nmpc__solver="ipopt"`` or ``**{"nmpc.solver": "ipopt"}``.

    Raises:
        InputError: unreadable log, missing topic, bad configuration key or value.
    """
    import pandas as pd

    from pvreplay.commands import run as runner

    cfg = load_config(config, preset=preset, overrides=overrides)
    if out is not None:
        run_dir = runner.output_dir_for(Path(log), Path(out))  # --out's meaning: the parent
        result = runner.run_log(log, run_dir, cfg, topics=topics, force=force, time_range=(start, end))
        written = pd.read_csv(result.frames_csv, keep_default_na=False, na_values=[""])
        written.attrs["run_dir"] = run_dir
        return written
    from pvreplay.io.stream.frames import FrameSource
    from pvreplay.pipeline.replay import ReplayPipeline

    camera = cfg.camera.intrinsics()
    with FrameSource(log, _range_options(cfg, topics, start, end), camera) as source:
        columns = runner.frame_columns(source)
        pipeline = ReplayPipeline(cfg, camera)
        rows = [values for _, _, _, values in runner.replay_rows(source, pipeline, columns)]
    df = pd.DataFrame(rows, columns=columns)
    for c in df.columns:  # "no value" is NaN, as when frames.csv is read back
        if pd.api.types.is_string_dtype(df[c]) or pd.api.types.is_object_dtype(df[c]):
            df[c] = df[c].mask(df[c] == "")
    return df


@dataclass(frozen=True)
class Model:
    """An identified line model ``s_k+1 = A s_k + B nu_k`` with the identification report.

    ``Q``/``R`` are the noise covariances the model carries (None: the filter's defaults).
    """

    linear: LinearModel
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def A(self) -> np.ndarray:
        return self.linear.A

    @property
    def B(self) -> np.ndarray:
        return self.linear.B

    @property
    def Q(self) -> np.ndarray | None:
        return self.linear.Q

    @property
    def R(self) -> np.ndarray | None:
        return self.linear.R

    @property
    def dt(self) -> float | None:
        return self.linear.dt

    @property
    def input_frame(self) -> str:
        return self.linear.input_frame

    def save(self, path: str | Path) -> Path:
        """Write ``model.json`` (what ``pvreplay run --model`` and ``kalman.model`` read)."""
        from pvreplay.pipeline.kalman import save_model

        return save_model(self.linear, path)


@_in_api_words
def identify(
    logs_or_csvs: str | Path | Sequence[str | Path],
    config: str | Path | Config | None = None,
    *,
    preset: str | None = None,
    start: TimeBound | None = None,
    end: TimeBound | None = None,
    **options: Any,
) -> Model:
    """Identify the pooled line model (DMD with control) from logs and/or ``frames.csv`` files.

    ``options`` are the fields of ``pvreplay.commands.identify.IdentifyOptions`` (``rank``,
    ``ridge``, ``dt``, ``inputs=("vx", "vy", "vz", "wz")``, ``input_frame``, ...), as the
    ``pvreplay identify`` flags; ``per_line`` and ``dynamics_only`` are not for this function
    (it returns the one pooled model). ``start``/``end`` cut every log (not CSVs) to a range.
    Nothing is written (the work folder is temporary); ``Model.save`` writes ``model.json``.
    """
    from pvreplay.commands.identify import IdentifyOptions
    from pvreplay.commands.identify import identify as run_identify
    from pvreplay.errors import InputError
    from pvreplay.pipeline.kalman import load_model

    if options.get("per_line") or options.get("dynamics_only"):
        raise InputError("pvreplay.identify returns the pooled model: use the CLI for per_line/dynamics_only")
    if "inputs" in options and isinstance(options["inputs"], list):
        options["inputs"] = tuple(options["inputs"])
    opts = IdentifyOptions(**{"plots": False, **options})
    cfg = load_config(config, preset=preset)
    paths = [logs_or_csvs] if isinstance(logs_or_csvs, str | Path) else list(logs_or_csvs)
    with tempfile.TemporaryDirectory(prefix="pvreplay-identify-") as tmp:
        result = run_identify(paths, tmp, opts, cfg, time_range=(start, end))
        linear = load_model(result.models["pooled"])
    return Model(linear, result.report)


@dataclass(frozen=True)
class ReportTables:
    """The tables of ``pvreplay report`` as DataFrames (``report.html`` shows the same numbers).

    ``across``: per grid time ``t_s``, the mean, std and number of runs of ``|x|`` per
    signal; ``per_run``: one row per run (final values, status counts); ``runtime``: the
    per-stage run times per run next to the paper's Table 3.
    """

    across: pd.DataFrame
    per_run: pd.DataFrame
    runtime: pd.DataFrame
    runs: tuple[str, ...]
    run_dirs: tuple[Path, ...] = ()

    def save(self, out: str | Path, *, force: bool = False) -> Path:
        """Write the whole report (CSVs, figures, ``report.html``) into ``out``, as ``pvreplay report``."""
        from pvreplay.commands.report import ReportOptions, write_report

        write_report(self.run_dirs, out, ReportOptions(force=force))
        return Path(out)


@_in_api_words
def report(
    run_dirs: str | Path | Sequence[str | Path],
    *,
    signals: Sequence[str] | None = None,
    grid_s: float = 0.05,
    final_window_s: float = 5.0,
    valid_statuses: Sequence[str] | None = None,
) -> ReportTables:
    """Batch statistics over folders of ``pvreplay run`` (or parents of several); writes nothing."""
    import pandas as pd

    from pvreplay.commands.report import ReportOptions, ordered_statuses
    from pvreplay.errors import InputError
    from pvreplay.report import batch

    defaults = ReportOptions()
    opts: ReportOptions = ReportOptions(
        grid_s=grid_s,
        signals=defaults.signals if signals is None else tuple(signals),
        final_window_s=final_window_s,
        valid_statuses=defaults.valid_statuses if valid_statuses is None else tuple(valid_statuses),
    ).checked()
    dirs = [run_dirs] if isinstance(run_dirs, str | Path) else list(run_dirs)
    if not dirs:
        raise InputError("no RUN_DIR given")
    runs = batch.load_runs(dirs, opts.signals)
    across = batch.across_runs(runs, opts.signals, opts.grid_s, opts.valid_statuses)
    known = ordered_statuses(s for r in runs for s in r.status.tolist())
    per_run = [
        batch.per_run_row(r, opts.signals, opts.final_window_s, opts.valid_statuses, known) for r in runs
    ]
    across_cols = ["t_s"] + [f"{s}_{k}" for s in opts.signals for k in ("mean", "std", "n_runs")]
    return ReportTables(
        across=pd.DataFrame(list(across.rows()), columns=across_cols),
        per_run=pd.DataFrame(per_run),
        runtime=pd.DataFrame(batch.runtime_rows(runs)),
        runs=tuple(r.name for r in runs),
        run_dirs=tuple(r.path for r in runs),
    )


def sample() -> Path:
    """The bundled 10 s inspection flight (an MCAP), e.g. to try the API without a log of your own."""
    from pvreplay.commands.run import default_sample

    return default_sample()

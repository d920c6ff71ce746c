"""``docs/outputs.md`` and the ``frames.csv`` columns cannot drift apart (issue 12, item 7)."""

from __future__ import annotations

import csv
from pathlib import Path

from pvreplay.commands.run import run_log
from pvreplay.pipeline.replay import COLUMNS
from pvreplay.records import DERIVED_COLUMNS, FRAME_COLUMNS, columns_markdown
from pvreplay.settings.pipeline import load_config
from tests.test_runner import FRAME_NS, T0, write_log

DOC = Path(__file__).resolve().parents[1] / "docs" / "outputs.md"


def test_every_column_is_documented_once_in_file_order() -> None:
    assert list(FRAME_COLUMNS) == [*COLUMNS, *DERIVED_COLUMNS]
    assert all(text.strip() for _, text in FRAME_COLUMNS.values())


def test_committed_doc_is_the_generated_one() -> None:
    assert DOC.read_text(encoding="utf-8") == columns_markdown(), (
        "docs/outputs.md is stale: run `python -m pvreplay.records --markdown > docs/outputs.md`"
    )
    for name in FRAME_COLUMNS:
        assert f"| `{name}` |" in DOC.read_text(encoding="utf-8")


def test_written_header_and_t_s(tmp_path: Path) -> None:
    log = write_log(tmp_path / "flight.mcap", n=4, broken=False)
    result = run_log(log, tmp_path / "out", load_config())
    with result.frames_csv.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        assert list(reader.fieldnames or []) == list(FRAME_COLUMNS)  # the log has commands
    # t_s is the stamp difference to the first row: the fixture's frames are FRAME_NS apart
    assert [float(r["t_s"]) for r in rows] == [k * FRAME_NS / 1e9 for k in range(4)]
    assert int(rows[0]["t_ns"]) == T0

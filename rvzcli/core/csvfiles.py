"""Every CSV file rvz writes or reads goes through here, with pandas.

The bytes are those the csv module wrote before: a header line, `\\n` line ends, minimal quoting,
floats as `repr` (the shortest text that reads back to the same double, `nan` for NaN), integers and
strings as they are. pandas formats a float64 column exactly so (numpy's shortest round-trip
digits, with `na_rep="nan"`), and a float in an object column with `str`, which is `repr` too.
Columns named in `blank_missing` write NaN as an empty cell instead (compare.csv's paper values).

Reading gives back the same doubles: pandas 3's parser rounds correctly (a test writes random
doubles and reads them back bit for bit). pandas is imported on first use, so importing this module
(and the CLI) stays cheap. `write_rows` writes the same bytes from plain rows with the csv module
(pandas' own writer underneath), without importing pandas: a run's two tables are written so, which
saves `rvz simulate` the pandas import (a test checks the bytes against `to_csv_text`).
"""

from __future__ import annotations

import csv
import io
import os
import warnings
from collections.abc import Callable, Collection, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

LINE_END = "\n"
NAN_TEXT = "nan"  # repr(math.nan)


def to_csv_text(frame: pd.DataFrame, *, index: bool = False, header: bool = True,
                blank_missing: Collection[str] = ()) -> str:
    """The CSV text of `frame` (see the module docstring for the format)."""
    out = frame
    if blank_missing:
        out = frame.copy()
        for column in blank_missing:
            values = out[column].astype(object)
            out[column] = values.where(values.notna(), "")
    return out.to_csv(index=index, header=header, lineterminator=LINE_END, na_rep=NAN_TEXT)


def write_csv(frame: pd.DataFrame, path: Path, *, index: bool = False,
              blank_missing: Collection[str] = ()) -> None:
    """Write `frame` to `path` atomically (a `.part` file beside it, then renamed over it); an
    interruption removes the part file."""
    _write_atomically(path, lambda: to_csv_text(frame, index=index, blank_missing=blank_missing))


def rows_csv_text(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """The CSV text of a header and rows, as `to_csv_text` writes a frame of the same cells: floats
    by `repr` (`nan`, `inf`), None as `nan`, ints and strings as they are, minimal quoting, `\\n`."""
    return _csv_lines([header]) + _csv_lines(row if None not in row else [NAN_TEXT if cell is None else cell
                                                                       for cell in row] for row in rows)


def _csv_lines(rows: Iterable[Sequence[Any]]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator=LINE_END, quoting=csv.QUOTE_MINIMAL).writerows(rows)
    return buffer.getvalue()


def float_rows_csv_text(header: Sequence[str], rows: Iterable[Sequence[float]]) -> str:
    """`rows_csv_text` of rows whose cells are all Python floats (a timeseries), about a third
    faster: each row joined from the floats' repr, which never needs quoting."""
    text = rows_csv_text(header, ())
    return text + "".join([",".join(map(float.__repr__, row)) + LINE_END for row in rows])


def write_rows(header: Sequence[str], rows: Iterable[Sequence[Any]], path: Path, *, floats: bool = False) -> None:
    """`rows_csv_text` written to `path` atomically, as `write_csv` does (no pandas import);
    `floats`: every cell is a float (`float_rows_csv_text`)."""
    _write_atomically(path, lambda: (float_rows_csv_text if floats else rows_csv_text)(header, rows))


def _write_atomically(path: Path, text: Callable[[], str]) -> None:
    tmp = path.with_name(path.name + ".part")
    try:
        tmp.write_text(text(), encoding="utf-8", newline="")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def append_csv_row(path: Path, row: Sequence[Any]) -> None:
    """Append one row (cells already formatted, or ints/strings) and flush it to the OS: the line
    `to_csv_text` writes for a one-row object frame, written with the csv module (a sweep appends
    a row per run in its parent process; pandas' frame cost about 1 ms of it)."""
    text = rows_csv_text((), [row]).removeprefix(LINE_END)  # (the empty header's line dropped)
    with path.open("a", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()


def read_csv(path: Path, *, index_col: str | None = None) -> pd.DataFrame:
    """A CSV file with pandas' types: numbers as int64/float64 (`nan` and empty cells as NaN),
    text as strings. A row with more cells than the header is an error (ValueError)."""
    return _strict_read(path, index_col)


def read_csv_text(path: Path, *, index_col: str | None = None) -> pd.DataFrame:
    """A CSV file with every cell as the text written (empty cells as "", nothing converted).
    A row with more cells than the header is an error (ValueError); a shorter row reads as if its
    missing cells were empty."""
    return _strict_read(path, index_col, dtype=str, keep_default_na=False)


def _strict_read(path: Path, index_col: str | None, **options: Any) -> pd.DataFrame:
    import pandas as pd

    with warnings.catch_warnings():
        # pandas warns, and drops cells, when a first row is longer than the header
        warnings.simplefilter("error", pd.errors.ParserWarning)
        try:
            return pd.read_csv(path, index_col=False if index_col is None else index_col, encoding="utf-8",
                               **options)
        except pd.errors.ParserWarning as exc:
            raise ValueError(f"{path}: {exc}") from None

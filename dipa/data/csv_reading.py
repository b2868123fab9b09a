"""Reading trajectory csv files with one clear error for each kind of malformed input."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from dipa.errors import UserInputError

GZIP_MAGIC = b"\x1f\x8b"


def files_under(folder: Path) -> list[Path]:
    """Every file under `folder`, sorted, following symlinked folders (a data folder often
    links its recordings in) but visiting each real folder once, so a link loop ends.
    Hidden folders are skipped: they are staging areas of unfinished runs, never data."""
    found: list[Path] = []
    seen: set[str] = set()
    for root, dirs, names in os.walk(folder, followlinks=True):
        real = os.path.realpath(root)
        if real in seen:
            dirs[:] = []
            continue
        seen.add(real)
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        found += [Path(root) / n for n in names if not n.startswith(".") and (Path(root) / n).is_file()]
    return sorted(found)


def first_line(path: Path, expected: str) -> str:
    """The file's first line as text, or one UserInputError for what a csv reader would trip
    over: a missing or empty file, gzip or other binary bytes, text that is not UTF-8."""
    if not path.is_file():
        raise UserInputError(f"{path}: file not found")
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head:
        raise UserInputError(f"{path}: file is empty; expected {expected}")
    if head.startswith(GZIP_MAGIC):
        raise UserInputError(f"{path}: is gzip-compressed; decompress it first (gunzip -c {path.name} > plain.csv)")
    not_text = f"{path}: holds binary or non-UTF-8 bytes, not csv text; expected {expected}"
    if b"\0" in head:
        raise UserInputError(not_text)
    try:
        return head.split(b"\n", 1)[0].decode("utf-8").rstrip("\r")
    except UnicodeDecodeError:
        raise UserInputError(not_text) from None


def read_csv_checked(path: Path, required: tuple[str, ...], numeric: tuple[str, ...],
                     first_data_line: int = 2, whole: tuple[str, ...] = (), **read_kwargs) -> pd.DataFrame:
    """Read a csv, requiring columns, finite numeric values and whole numbers in the
    `whole` columns (ids, frames); errors name file, line, column.

    Line numbers are as an editor shows them: data starts on `first_data_line` (2 after a
    header line, 1 without).
    """
    first_line(path, f"a header with {', '.join(required)}")
    try:
        names = read_kwargs.get("names") or pd.read_csv(path, nrows=0, sep=read_kwargs.get("sep", ",")).columns
        text_cols = [c for c in names if c not in numeric]
        df = pd.read_csv(path, dtype=dict.fromkeys(text_cols, str), keep_default_na=False, na_values=[""],
                         **read_kwargs)
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{path}: not a readable csv ({str(exc).strip().splitlines()[-1]})") from None
    except pd.errors.EmptyDataError:
        raise UserInputError(f"{path}: file is empty; expected a header with {', '.join(required)}") from None
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise UserInputError(
            f"{path}: missing column(s) {', '.join(missing)} (found {', '.join(map(str, df.columns))})"
        )
    for col in numeric:
        if col not in df.columns:
            continue
        values = pd.to_numeric(df[col], errors="coerce") if not pd.api.types.is_numeric_dtype(df[col]) else df[col]
        bad = ~np.isfinite(values.to_numpy(dtype=float))
        if bad.any():
            i = int(np.argmax(bad))
            raw = df[col].iloc[i]
            what = ("is empty or NaN (truncated line?)" if pd.isna(raw) or str(raw).lower() == "nan"
                    else f"is {raw!r}, not a number" if isinstance(raw, str) else f"is {raw}, not a finite number")
            raise UserInputError(f"{path}: line {i + first_data_line}, column '{col}' {what}")
        if col in whole:
            fractional = values.to_numpy(dtype=float) % 1 != 0
            if fractional.any():
                i = int(np.argmax(fractional))
                raise UserInputError(f"{path}: line {i + first_data_line}, column '{col}' is {values.iloc[i]:g}; "
                                     "it must be a whole number")
        df[col] = values
    return df

"""Reading trajectory csv files with one clear error for each kind of malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from dipa.errors import UserInputError


def read_csv_checked(path: Path, required: tuple[str, ...], numeric: tuple[str, ...],
                     **read_kwargs) -> pd.DataFrame:
    """Read a csv, requiring columns and finite numeric values; errors name file, line, column.

    Line numbers count the header as line 1, as an editor shows them.
    """
    if not path.is_file():
        raise UserInputError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, **read_kwargs)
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
        raw = df[col]
        values = pd.to_numeric(raw, errors="coerce")
        bad = ~np.isfinite(values.to_numpy(dtype=float))
        if bad.any():
            i = int(np.argmax(bad))
            what = "is empty (truncated line?)" if raw.iloc[i] == "" else f"is {raw.iloc[i]!r}, not a number"
            raise UserInputError(f"{path}: line {i + 2}, column '{col}' {what}")
        df[col] = values
    return df

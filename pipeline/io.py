"""File output that never leaves a partial result: write to a temporary file, then rename."""
from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
import warnings
from typing import TYPE_CHECKING, Any, Iterator, Sequence

if TYPE_CHECKING:
    import pandas as pd
# numpy and pandas are imported where a table is read (a stage that reads only JSON, the report,
# starts without them: pandas alone takes 0.4-1.4 s to import)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Every temporary output is named ``.<final name>.partial-<random>[suffix]`` (a file) or
# ``.<folder>.partial-<random>`` (a folder of outputs), so that the leftovers of a killed run can be
# told from anything else and removed by the next run (:func:`pipeline.results_lock.sweep_partials`).
PARTIAL_MARK = ".partial-"


def partial_prefix(name: str) -> str:
    """Prefix of the temporary twin of the output called ``name``."""
    return f".{name}{PARTIAL_MARK}"


@contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    On an exception the temporary file is removed and ``path`` is left untouched; after a kill
    (no exception handler runs) the next run removes it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=partial_prefix(path.name), suffix=suffix or path.suffix,
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0600; give the result the permissions any new file would get.
        os.chmod(tmp_path, 0o666 & ~_current_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _jsonable(value: Any) -> Any:
    np = sys.modules.get("numpy")   # no numpy values can exist where numpy was never imported
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if np is not None and isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if np is not None and isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float) or (np is not None and isinstance(value, np.floating)):
        v = float(value)
        return None if not math.isfinite(v) else v
    if np is not None and isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as indented JSON atomically; NaN/inf become ``null``."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_jsonable(data), indent=2, sort_keys=False) + "\n",
                       encoding="utf-8")


def write_csv(path: str | Path, frame: pd.DataFrame, *, float_format: str = "%.15g") -> None:
    """Write ``frame`` as comma-separated CSV with a header row, atomically.

    15 significant digits: a log clock in Unix seconds (a ROS bag's stamps, ~1.7e9 s) keeps
    10 microseconds (9 digits would round it to whole seconds).
    """
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format=float_format)


def read_json(path: str | Path) -> dict:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def read_json_object(path: str | Path, *, drive: str | None = None, keys: Sequence[str] = (),
                     numbers: Sequence[str] = (), numbers_or_null: Sequence[str] = ()) -> dict:
    """Read a JSON file that must hold an object.

    Parameters
    ----------
    path : str or Path
        The JSON file.
    drive : str, optional
        The drive id, named in the error.
    keys : sequence of str
        Keys the object must have (any value, ``null`` included).
    numbers : sequence of str
        Keys whose values must be finite numbers (not booleans, not ``null``).
    numbers_or_null : sequence of str
        Keys whose values, where the key is present, must be numbers or ``null``.

    Returns
    -------
    dict
        The object.

    Raises
    ------
    PipelineError
        Naming the file (and the key): the file is missing, unreadable, empty, not JSON, not an
        object, lacks one of ``keys`` or ``numbers``, or a value of ``numbers`` /
        ``numbers_or_null`` has the wrong type.
    """
    from pipeline.errors import PipelineError

    try:
        data = read_json(path)
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        if isinstance(exc, json.JSONDecodeError) and not exc.doc.strip():
            raise PipelineError("the file is empty (expected a JSON object)", drive=drive,
                                file=path) from None
        raise PipelineError(f"cannot read JSON: {exc}", drive=drive, file=path) from None
    if not isinstance(data, dict):
        raise PipelineError(f"expected a JSON object, got {type(data).__name__}", drive=drive,
                            file=path)
    for key in (*keys, *numbers):
        if key not in data:
            raise PipelineError("key missing", drive=drive, file=path, key=key)
    for key in numbers:
        value = data[key]
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value)):
            raise PipelineError(f"expected a finite number, got {value!r}", drive=drive, file=path,
                                key=key)
    for key in numbers_or_null:
        value = data.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise PipelineError(f"expected a number or null, got {value!r}", drive=drive, file=path,
                                key=key)
    return data


# docs/formats.md, "Results": every column of the pipeline's tables is a number, except track.csv `lost`
# (a boolean) and slip.csv `phase` (a phase name).
TEXT_COLUMNS = ("lost", "phase")


def read_csv_table(path: str | Path, *, columns: Sequence[str] = (), drive: str | None = None,
                   text_columns: Sequence[str] = TEXT_COLUMNS) -> pd.DataFrame:
    """Read a comma-separated table with a header row, checking its required columns.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    columns : sequence of str
        Columns the table must have. Those not in ``text_columns`` must hold numbers (empty cells,
        read as NaN, are allowed: a lost frame has no position).
    drive : str, optional
        The drive id, named in the error.
    text_columns : sequence of str
        Required columns that are not numeric (by default ``lost`` and ``phase``).

    Returns
    -------
    DataFrame
        The table as pandas reads it (no index column), at least one row.

    Raises
    ------
    PipelineError
        Naming the file (and the column): the file is missing, unreadable, empty, not CSV text,
        has a row with more fields than the header, has no data rows, lacks a column of
        ``columns``, or a numeric column holds something that is not a number.
    """
    import numpy as np
    import pandas as pd

    from pipeline.errors import PipelineError

    expected = f" (expected columns {', '.join(columns)})" if columns else ""
    try:
        with warnings.catch_warnings():
            # A row longer than the header: pandas would drop fields (or take some as an index).
            warnings.simplefilter("error", pd.errors.ParserWarning)
            frame = pd.read_csv(path, index_col=False)
    except pd.errors.EmptyDataError:
        raise PipelineError(f"the file is empty{expected}", drive=drive, file=path) from None
    except UnicodeDecodeError:
        raise PipelineError(f"not a CSV table: the file is not UTF-8 text{expected}", drive=drive,
                            file=path) from None
    except (OSError, ValueError, pd.errors.ParserWarning) as exc:  # ParserError is a ValueError
        problem = " ".join(str(exc).split())
        raise PipelineError(f"cannot read CSV: {problem}", drive=drive, file=path) from None
    for col in columns:
        if col not in frame.columns:
            raise PipelineError(f"column missing{expected}", drive=drive, file=path, key=col)
    if len(frame) == 0:
        raise PipelineError(f"the table has a header but no rows{expected}", drive=drive,
                            file=path)
    for col in columns:
        if col in text_columns:
            continue
        values = frame[col]
        if pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values):
            continue
        numeric = pd.to_numeric(values, errors="coerce")
        bad = numeric.isna() & values.notna()
        if bool(pd.api.types.is_bool_dtype(values)) or bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
            raise PipelineError(f"expected numbers, got {str(values.iloc[row])!r} in data row {row + 1}",
                                drive=drive, file=path, key=col)
        frame[col] = numeric
    return frame


def read_yaml_object(path: str | Path, *, drive: str | None = None) -> dict:
    """Read a YAML file (a drive's ``drive.yaml``) that must hold a mapping.

    Raises
    ------
    PipelineError
        Naming the file: it is missing, unreadable, not valid YAML (with the line), empty or not a
        mapping.
    """
    from pipeline.config import read_yaml
    from pipeline.errors import PipelineError

    try:
        data = read_yaml(Path(path))
    except OSError as exc:
        raise PipelineError(f"cannot read YAML: {exc}", drive=drive, file=path) from None
    except PipelineError as exc:
        raise exc.with_context(drive=drive, file=path) from None
    if not isinstance(data, dict):
        what = "the file is empty" if data is None else f"got {type(data).__name__}"
        raise PipelineError(f"expected a YAML mapping ({what})", drive=drive, file=path)
    return data

"""Writing CSV files fast: numeric columns through pyarrow, the header and comments written here."""

from __future__ import annotations

import numpy as np

__all__ = ["csv_bytes"]


def csv_bytes(columns: dict, comments=()) -> bytes:
    """A CSV of ``columns`` (name -> 1-d array; floats written exactly, shortest form) after ``# comments``.

    pyarrow writes the rows (a float's shortest round-trip text), the header
    is written here, unquoted.
    """
    import io

    import pyarrow as pa
    import pyarrow.csv as pacsv

    head = "".join(f"# {c}\n" for c in comments) + ",".join(columns) + "\n"
    out = io.BytesIO()
    out.write(head.encode("utf-8"))
    arrays = []
    for v in columns.values():        # from the buffers: pa.array() would import pandas (0.5 s)
        v = np.ascontiguousarray(v)
        v = v.astype(np.float64 if v.dtype.kind == "f" else np.int64, copy=False)
        kind = pa.float64() if v.dtype.kind == "f" else pa.int64()
        arrays.append(pa.Array.from_buffers(kind, len(v), [None, pa.py_buffer(v)]))
    table = pa.Table.from_arrays(arrays, names=list(columns))
    pacsv.write_csv(table, out, pacsv.WriteOptions(include_header=False))
    return out.getvalue()

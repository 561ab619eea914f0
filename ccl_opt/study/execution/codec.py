"""Case results as plain data: a JSON form that reading can never turn into code.

:func:`encode` turns a case result (what the runners of
:mod:`ccl_opt.study.execution.cases` and robust sizing's Monte Carlos return) into
JSON-compatible values, :func:`decode` gives the same object back: equal values of the
same types, every float bit for bit. The checkpoint chunks of
:mod:`ccl_opt.study.execution.checkpoint` are written in this form.

Plain JSON stands for itself: ``null``, ``true``/``false``, strings, integers, finite
floats (written by ``repr``, which round-trips exactly, ``-0.0`` included), lists, and
mappings whose keys are strings not starting with ``$``. Everything else is a mapping
with a single ``$``-key naming what it is:

* ``{"$float": "<16 hex digits>"}`` a non-finite float (its IEEE 754 bits, so the sign
  and payload of a NaN are kept);
* ``{"$tuple": [...]}``; ``{"$dict": [[key, value], ...]}`` a mapping with other keys;
* ``{"$np": "<f8", "hex": "..."}`` a numpy scalar (bool, integer, float or complex),
  its bytes;
* ``{"$ndarray": "<f8", "shape": [...], "b64": "..."}`` a numpy array of such a dtype;
* ``{"$frame": {...}}`` a pandas DataFrame: column labels, index, and per column its
  dtype and values (numpy columns as ``$ndarray``, other columns as a list);
* ``{"$array": {...}}`` a :class:`ccl_opt.array.Array` as
  :func:`ccl_opt.study.schema.arrayspec.array_dict` writes it;
* ``{"$failure": {...}}`` a :class:`ccl_opt.study.execution.parallel.TaskFailure`.

Decoding builds only these types, from an allowlist of dtypes; anything else raises
:class:`DataFormError` (never an other exception), so a damaged or crafted file is
refused, not run.
"""

from __future__ import annotations

import base64
import math
import re
import struct
from typing import Any

import numpy as np
import pandas as pd

#: numpy dtypes a scalar or an array may have: bool, signed and unsigned integers,
#: floats and complex numbers, of either byte order.
_DTYPE = re.compile(r"^[<>|=]?(b1|[iu][1248]|f[248]|c(8|16))$")
#: pandas column dtypes besides numpy's: their values are kept as a list.
_EXTENSION_DTYPES = ("object", "str", "string", "boolean", "Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16",
                     "UInt32", "UInt64", "Float32", "Float64")
_TAGS = ("$float", "$tuple", "$dict", "$np", "$ndarray", "$frame", "$array", "$failure")


class DataFormError(ValueError):
    """Data that is not the form :func:`encode` writes (damaged, edited or crafted)."""


# -- encoding --------------------------------------------------------------------------
def encode(obj: Any) -> Any:
    """``obj`` as JSON-compatible values (see the module docstring). Raises TypeError
    naming a type that has no data form."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.generic):  # before float: np.float64 is a float
        dt = _dtype_str(obj.dtype, "numpy scalar")
        return {"$np": dt, "hex": np.asarray(obj).tobytes().hex()}
    if isinstance(obj, int):
        return obj
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        return {"$float": struct.pack(">d", obj).hex()}
    if isinstance(obj, list):
        return [encode(x) for x in obj]
    if isinstance(obj, tuple):
        return {"$tuple": [encode(x) for x in obj]}
    if isinstance(obj, dict):
        if all(isinstance(k, str) and not k.startswith("$") for k in obj):
            return {k: encode(v) for k, v in obj.items()}
        return {"$dict": [[encode(k), encode(v)] for k, v in obj.items()]}
    if isinstance(obj, np.ndarray):
        return _encode_ndarray(obj)
    if isinstance(obj, pd.DataFrame):
        return {"$frame": _encode_frame(obj)}
    from ccl_opt.array import Array

    if isinstance(obj, Array):
        from ccl_opt.study.schema.arrayspec import array_dict

        return {"$array": encode(array_dict(obj))}
    from ccl_opt.study.execution.parallel import TaskFailure

    if isinstance(obj, TaskFailure):
        return {"$failure": {"index": obj.index, "error": obj.error, "message": obj.message,
                             "traceback": obj.traceback}}
    raise TypeError(f"a result of type {type(obj).__name__} has no data form")


def _dtype_str(dt: np.dtype, what: str) -> str:
    s = dt.str
    if not _DTYPE.match(s):
        raise TypeError(f"a {what} of dtype {dt} has no data form")
    return s


def _encode_ndarray(a: np.ndarray) -> dict:
    dt = _dtype_str(a.dtype, "numpy array")
    return {"$ndarray": dt, "shape": list(a.shape), "b64": base64.b64encode(np.ascontiguousarray(a).tobytes()).decode()}


def _encode_index(ix: pd.Index) -> dict:
    if isinstance(ix, pd.RangeIndex):
        return {"range": [int(ix.start), int(ix.stop), int(ix.step)], "name": encode(ix.name)}
    return {"values": _encode_column(pd.Series(ix, copy=False)), "name": encode(ix.name)}


def _encode_column(s: pd.Series) -> dict:
    dt = s.dtype
    if isinstance(dt, np.dtype) and dt.kind != "O":
        return {"dtype": _dtype_str(dt, "column"), "data": _encode_ndarray(s.to_numpy())}
    name = str(dt)
    if name not in _EXTENSION_DTYPES:
        raise TypeError(f"a column of dtype {name} has no data form")
    values = [None if v is pd.NA else v for v in s.astype(object).tolist()]
    return {"dtype": name, "values": [encode(v) for v in values]}


def _encode_frame(df: pd.DataFrame) -> dict:
    if df.columns.duplicated().any():
        raise TypeError("a DataFrame with duplicate column labels has no data form")
    return {"columns": [encode(c) for c in df.columns], "columns_dtype": str(df.columns.dtype),
            "index": _encode_index(df.index), "data": [_encode_column(df[c]) for c in df.columns]}


# -- decoding --------------------------------------------------------------------------
def decode(data: Any) -> Any:
    """The object :func:`encode` gave ``data`` for. Raises DataFormError for anything
    that is not that form."""
    try:
        return _decode(data, 0)
    except DataFormError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, OverflowError, RecursionError) as exc:
        raise DataFormError(f"not a case result ({type(exc).__name__}: {exc})") from None


_MAX_DEPTH = 200


def _decode(d: Any, depth: int) -> Any:
    if depth > _MAX_DEPTH:
        raise DataFormError(f"nested more than {_MAX_DEPTH} levels deep")
    if d is None or isinstance(d, (bool, str, int, float)):
        return d
    if isinstance(d, list):
        return [_decode(x, depth + 1) for x in d]
    if not isinstance(d, dict):
        raise DataFormError(f"a value of type {type(d).__name__}")
    tags = [k for k in d if isinstance(k, str) and k.startswith("$")]
    if not tags:
        return {k: _decode(v, depth + 1) for k, v in d.items()}
    tag = tags[0]
    if tag not in _TAGS:
        raise DataFormError(f"unknown tag {tag!r}")
    v = d[tag]
    if tag == "$float":
        if not (isinstance(v, str) and re.fullmatch(r"[0-9a-f]{16}", v)):
            raise DataFormError(f"$float = {v!r}: expected 16 hex digits")
        x = struct.unpack(">d", bytes.fromhex(v))[0]
        if math.isfinite(x):
            raise DataFormError(f"$float = {v!r}: a finite float is written as a number")
        return x
    if tag == "$tuple":
        return tuple(_decode(x, depth + 1) for x in _list(v, tag))
    if tag == "$dict":
        out = {}
        for kv in _list(v, tag):
            k, val = _list(kv, "$dict item")
            k = _decode(k, depth + 1)
            hash(k)
            out[k] = _decode(val, depth + 1)
        return out
    if tag == "$np":
        dt = _dtype(v)
        raw = _hex(d.get("hex"))
        if len(raw) != dt.itemsize:
            raise DataFormError(f"$np {v}: {len(raw)} bytes; expected {dt.itemsize}")
        return np.frombuffer(raw, dtype=dt)[0]
    if tag == "$ndarray":
        return _decode_ndarray(d)
    if tag == "$frame":
        return _decode_frame(v, depth)
    if tag == "$array":
        from ccl_opt.study.schema.arrayspec import array_from_dict

        return array_from_dict(_decode(v, depth + 1))
    # $failure
    from ccl_opt.study.execution.parallel import TaskFailure

    if not isinstance(v, dict) or set(v) != {"index", "error", "message", "traceback"}:
        raise DataFormError("$failure: expected index, error, message and traceback")
    if not (isinstance(v["index"], int) and not isinstance(v["index"], bool)) or \
            not all(isinstance(v[k], str) for k in ("error", "message", "traceback")):
        raise DataFormError("$failure: expected an integer index and text")
    return TaskFailure(v["index"], v["error"], v["message"], v["traceback"])


def _list(v: Any, what: str) -> list:
    if not isinstance(v, list):
        raise DataFormError(f"{what}: expected a list, got {type(v).__name__}")
    return v


def _dtype(s: Any) -> np.dtype:
    if not (isinstance(s, str) and _DTYPE.match(s)):
        raise DataFormError(f"dtype {s!r}: expected a numeric or bool dtype")
    return np.dtype(s)


def _hex(s: Any) -> bytes:
    if not (isinstance(s, str) and re.fullmatch(r"(?:[0-9a-f]{2})*", s)):
        raise DataFormError("expected hex digits")
    return bytes.fromhex(s)


def _decode_ndarray(d: dict) -> np.ndarray:
    dt = _dtype(d.get("$ndarray"))
    shape = d.get("shape")
    if not (isinstance(shape, list) and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in shape)):
        raise DataFormError(f"$ndarray shape {shape!r}: expected a list of sizes")
    b64 = d.get("b64")
    if not isinstance(b64, str):
        raise DataFormError("$ndarray: expected its bytes in 'b64'")
    try:
        raw = base64.b64decode(b64.encode("ascii"), validate=True)
    except ValueError:
        raise DataFormError("$ndarray: 'b64' is not base64") from None
    if len(raw) != math.prod(shape) * dt.itemsize:
        raise DataFormError(f"$ndarray: {len(raw)} bytes for shape {shape} of {dt}")
    return np.frombuffer(raw, dtype=dt).reshape(shape).copy()


def _decode_column(c: Any, depth: int) -> tuple[Any, Any]:
    """(values, dtype) of one encoded column."""
    if not isinstance(c, dict) or "dtype" not in c:
        raise DataFormError("a frame column: expected a mapping with its dtype")
    name = c["dtype"]
    if "data" in c:
        a = _decode_ndarray(c["data"]) if isinstance(c["data"], dict) else None
        if a is None or a.ndim != 1 or a.dtype.str != name:
            raise DataFormError(f"a frame column of dtype {name!r}: expected a 1-d array of that dtype")
        return a, a.dtype
    if name not in _EXTENSION_DTYPES:
        raise DataFormError(f"a frame column of dtype {name!r}: expected one of {', '.join(_EXTENSION_DTYPES)}")
    return [_decode(v, depth + 1) for v in _list(c.get("values"), "frame column values")], name


def _series(values, dtype) -> pd.Series:
    if isinstance(dtype, np.dtype):
        return pd.Series(values, dtype=dtype, copy=False)
    if dtype == "object":
        out = pd.Series([None] * len(values), dtype=object)
        for i, v in enumerate(values):  # element by element: no inference of a nested type
            out.iat[i] = v
        return out
    return pd.Series(values, dtype=dtype)


def _decode_frame(v: Any, depth: int) -> pd.DataFrame:
    if not isinstance(v, dict) or not {"columns", "index", "data"} <= set(v):
        raise DataFormError("$frame: expected columns, index and data")
    cols = [_decode(c, depth + 1) for c in _list(v["columns"], "$frame columns")]
    data = _list(v["data"], "$frame data")
    if len(cols) != len(data):
        raise DataFormError(f"$frame: {len(cols)} column labels for {len(data)} columns")
    ix = v["index"]
    if not isinstance(ix, dict):
        raise DataFormError("$frame index: expected a mapping")
    if "range" in ix:
        r = _list(ix["range"], "$frame index range")
        if len(r) != 3 or not all(isinstance(x, int) and not isinstance(x, bool) for x in r) or r[2] == 0:
            raise DataFormError("$frame index range: expected [start, stop, step]")
        index = pd.RangeIndex(r[0], r[1], r[2], name=_decode(ix.get("name"), depth + 1))
    else:
        vals, dt = _decode_column(ix.get("values"), depth)
        index = pd.Index(_series(vals, dt), name=_decode(ix.get("name"), depth + 1))
    n = len(index)
    series = {}
    for j, c in enumerate(data):
        vals, dt = _decode_column(c, depth)
        if len(vals) != n:
            raise DataFormError(f"$frame column {cols[j]!r}: {len(vals)} values for {n} rows")
        s = _series(vals, dt)
        s.index = index
        series[j] = s
    df = pd.DataFrame(series, index=index) if series else pd.DataFrame(index=index)
    cdt = v.get("columns_dtype")
    df.columns = pd.Index(cols, dtype=cdt if cdt in ("object", "str", "int64") else None)
    return df

"""Point-cloud files: PCD (PCL's: ascii, binary, binary_compressed) and PLY (ascii and binary).

Pure numpy, no PCL or Open3D needed. Reading never trusts a header: sizes are checked against the
bytes present before anything is allocated, and every malformed file raises
:class:`artimodel.errors.InputError` naming the file, what was expected and what was found.

Float32 data round-trips exactly: ``read_pcd(write_pcd(p)).points == p.astype(np.float32)``.
``binary_compressed`` uses LZF (PCL's compressor); the LZF codec here is a small pure-Python one
(:func:`lzf_decompress` reads any LZF stream; :func:`lzf_compress` emits literals and byte runs,
which any LZF reader, PCL's included, decodes).
"""

from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from .atomic import atomic_write_bytes

__all__ = [
    "PointCloud",
    "read_pcd",
    "write_pcd",
    "read_ply",
    "write_ply",
    "read_point_cloud",
    "write_point_cloud",
    "lzf_compress",
    "lzf_decompress",
]

#: Largest header accepted [bytes]; a PCD/PLY header is a few hundred bytes.
_MAX_HEADER = 64 * 1024


@dataclass(eq=False)
class PointCloud:
    """A point cloud as read from a file.

    Attributes
    ----------
    points : ndarray, shape (n_points, 3), float64
        x, y, z in the file's frame (exact copies of the stored float32 / float64 values); an
        organised cloud keeps its NaN points (no return) so that row-major order maps to pixels.
    fields : dict of str to ndarray, shape (n_points,) or (n_points, count)
        Every other per-point field (intensity, rgb, normal_x, ...), in the file's dtype.
    width, height : int
        Organised clouds have ``height > 1`` and ``width * height == n_points`` (row-major).
    viewpoint : ndarray, shape (7,)
        PCD acquisition viewpoint: tx ty tz qw qx qy qz.
    """

    points: NDArray[np.float64]
    fields: dict[str, NDArray[Any]] = field(default_factory=dict)
    width: int = 0
    height: int = 1
    viewpoint: NDArray[np.float64] = field(
        default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    )

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
        if not self.width:
            self.width = len(self.points)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def is_organized(self) -> bool:
        return self.height > 1

    def valid_points(self) -> NDArray[np.float64]:
        """Points with finite coordinates, shape (n_valid, 3)."""
        return self.points[np.all(np.isfinite(self.points), axis=1)]


# ----------------------------------------------------------------------------------------------
# LZF (the format of liblzf, which PCL uses for binary_compressed)


def lzf_decompress(data: bytes, out_len: int) -> bytes:
    """Decompress an LZF stream whose decompressed size is known.

    Parameters
    ----------
    data : bytes
        The compressed stream.
    out_len : int
        Expected decompressed size [bytes].

    Raises
    ------
    InputError
        When the stream is corrupt or does not decompress to ``out_len`` bytes.
    """
    src = memoryview(bytes(data))
    n = len(src)
    out = bytearray(out_len)
    ip = op = 0
    while ip < n:
        ctrl = src[ip]
        ip += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            length = ctrl + 1
            if ip + length > n or op + length > out_len:
                raise InputError("corrupt LZF data: a literal run goes past the end")
            out[op : op + length] = src[ip : ip + length]
            ip += length
            op += length
        else:  # back reference
            length = ctrl >> 5
            ref = op - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                if ip >= n:
                    raise InputError("corrupt LZF data: a back reference is cut short")
                length += src[ip]
                ip += 1
            if ip >= n:
                raise InputError("corrupt LZF data: a back reference is cut short")
            ref -= src[ip]
            ip += 1
            length += 2
            if ref < 0 or op + length > out_len:
                raise InputError("corrupt LZF data: a back reference points outside the data")
            dist = op - ref
            if dist >= length:
                out[op : op + length] = out[ref : ref + length]
            else:  # overlapping copy repeats the last `dist` bytes
                pattern = bytes(out[ref:op])
                reps = -(-length // dist)
                out[op : op + length] = (pattern * reps)[:length]
            op += length
    if op != out_len:
        raise InputError(f"corrupt LZF data: decompressed to {op} bytes, expected {out_len}")
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """Compress bytes into a valid LZF stream: back references for repeats at a distance of 1, 2,
    4 or 8 bytes (NaN padding, zero fields, constant columns of PCD's field-by-field layout),
    literals elsewhere.

    Not as tight as liblzf's hash-chain search, but vectorised, and any LZF reader (PCL's
    included) decodes it.
    """
    raw = bytes(data)
    buf = np.frombuffer(raw, dtype=np.uint8)
    n = len(buf)
    out = bytearray()
    # Candidate segments (start, length, distance): raw[s:s+L] == raw[s-d:s-d+L].
    segs: list[tuple[int, int, int]] = []
    for d in (1, 2, 4, 8):
        if n <= d:
            break
        eq = np.concatenate([[False], buf[d:] == buf[:-d], [False]])
        edges = np.flatnonzero(np.diff(eq.astype(np.int8)))
        a, b = edges[0::2], edges[1::2]
        keep = (b - a) >= 4
        segs += [(int(x) + d, int(y - x), d) for x, y in zip(a[keep], b[keep], strict=True)]
    segs.sort(key=lambda g: (g[0], -g[1]))
    pos = 0  # everything before pos is emitted

    def literals(end: int) -> None:
        p = pos
        while p < end:
            k = min(32, end - p)
            out.append(k - 1)
            out.extend(raw[p : p + k])
            p += k

    for start, length, d in segs:
        if start + length <= pos:
            continue
        if start < pos:  # trim the part already emitted
            length -= pos - start
            start = pos
        if length < 4:
            continue
        literals(start)
        pos = start
        remaining = length
        while remaining >= 3:
            k = min(remaining, 264)
            if remaining - k in (1, 2):  # leave at least 3 for the next reference
                k -= 3 - (remaining - k)
            code = k - 2
            off = d - 1
            if code < 7:
                out.append((code << 5) | (off >> 8))
            else:
                out.append((7 << 5) | (off >> 8))
                out.append(code - 7)
            out.append(off & 0xFF)
            remaining -= k
            pos += k
    literals(n)
    return bytes(out)


# ----------------------------------------------------------------------------------------------
# PCD

_PCD_TYPES = {
    ("F", 4): np.float32,
    ("F", 8): np.float64,
    ("U", 1): np.uint8,
    ("U", 2): np.uint16,
    ("U", 4): np.uint32,
    ("U", 8): np.uint64,
    ("I", 1): np.int8,
    ("I", 2): np.int16,
    ("I", 4): np.int32,
    ("I", 8): np.int64,
}
_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS")


def _read_bytes(path: Path, kind: str) -> bytes:
    if not path.is_file():
        raise InputError(f"Expected a {kind} file at {path}; it does not exist or is not a file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"Cannot read {kind} file {path}: {exc}") from exc
    if not data:
        raise InputError(f"Expected a {kind} file in {path}, got an empty file")
    return data


def _header_lines(data: bytes, path: Path, kind: str, end_token: bytes) -> tuple[list[str], int]:
    """Split off a text header ending with the line starting with ``end_token``; returns its
    lines and the byte offset of the body."""
    pos = 0
    lines: list[str] = []
    while True:
        nl = data.find(b"\n", pos, pos + _MAX_HEADER)
        if nl < 0:
            raise InputError(
                f"Expected a {kind} header ending in a '{end_token.decode()}' line in {path}, "
                "found none; the file is truncated or not a "
                f"{kind} file"
            )
        raw = data[pos:nl]
        pos = nl + 1
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise InputError(
                f"Expected an ASCII {kind} header in {path}, got binary bytes on header line "
                f"{len(lines) + 1}; this is not a {kind} file"
            ) from None
        lines.append(line)
        if line.split(maxsplit=1)[:1] == [end_token.decode()]:
            return lines, pos
        if pos > _MAX_HEADER:
            raise InputError(f"Expected a {kind} header under {_MAX_HEADER} bytes in {path}")


def _int_field(value: str, key: str, path: Path) -> int:
    try:
        v = int(value)
    except ValueError:
        raise InputError(f"Expected an integer {key} in {path}, got {value!r}") from None
    if v < 0:
        raise InputError(f"Expected a non-negative {key} in {path}, got {v}")
    return v


def _unique_names(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        k = seen.get(name, 0)
        seen[name] = k + 1
        out.append(name if k == 0 else f"{name}__{k}")
    return out


def read_pcd(path: str | os.PathLike[str]) -> PointCloud:
    """Read a PCD file (v0.5-0.7; DATA ascii, binary or binary_compressed).

    Returns
    -------
    cloud : PointCloud
        ``points`` from fields x, y, z (float64 copies of the stored values); other fields in
        ``cloud.fields``.
    """
    path = Path(path)
    data = _read_bytes(path, "PCD")
    lines, body = _header_lines(data, path, "PCD", b"DATA")
    hdr: dict[str, list[str]] = {}
    for line in lines:
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        hdr[parts[0].upper()] = parts[1:]
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA"):
        if key not in hdr or not hdr[key]:
            raise InputError(
                f"Expected a '{key}' line in the PCD header of {path}, found only "
                f"{[k for k in hdr if k in _PCD_KEYS or k == 'DATA']}; this is not a PCD file"
            )
    names = hdr["FIELDS"]
    n_f = len(names)
    sizes = [_int_field(s, "SIZE", path) for s in hdr["SIZE"]]
    types = [t.upper() for t in hdr["TYPE"]]
    counts = [_int_field(c, "COUNT", path) for c in hdr.get("COUNT", ["1"] * n_f)]
    if not (len(sizes) == len(types) == len(counts) == n_f):
        raise InputError(
            f"Expected as many SIZE, TYPE and COUNT entries as FIELDS ({n_f}) in {path}, got "
            f"{len(sizes)}, {len(types)} and {len(counts)}"
        )
    dtypes = []
    for name, s, t, c in zip(names, sizes, types, counts, strict=True):
        if (t, s) not in _PCD_TYPES:
            raise InputError(
                f"Expected PCD field types F4, F8, U1-U8 or I1-I8 in {path}, got {t}{s} for "
                f"field {name!r}"
            )
        if c < 1:
            raise InputError(f"Expected COUNT >= 1 for field {name!r} in {path}, got {c}")
        dtypes.append((_PCD_TYPES[(t, s)], c))
    width = _int_field(hdr["WIDTH"][0], "WIDTH", path)
    height = _int_field(hdr["HEIGHT"][0], "HEIGHT", path)
    n = _int_field(hdr["POINTS"][0], "POINTS", path) if "POINTS" in hdr else width * height
    if width * height != n:
        raise InputError(
            f"Expected WIDTH x HEIGHT = POINTS in {path}, got {width} x {height} != {n}"
        )
    viewpoint = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    if "VIEWPOINT" in hdr:
        try:
            vp = np.array([float(v) for v in hdr["VIEWPOINT"]])
        except ValueError:
            raise InputError(f"Expected 7 numbers on the VIEWPOINT line of {path}") from None
        if vp.shape != (7,) or not np.all(np.isfinite(vp)):
            raise InputError(f"Expected 7 finite numbers on the VIEWPOINT line of {path}")
        viewpoint = vp
    uniq = _unique_names(names)
    le = [
        (u, np.dtype(dt).newbyteorder("<"), (c,) if c > 1 else ())
        for u, (dt, c) in zip(uniq, dtypes, strict=True)
    ]
    row = np.dtype([(u, dt, shp) for u, dt, shp in le])
    kind = hdr["DATA"][0].lower()
    payload = data[body:]
    if kind == "ascii":
        table = _pcd_ascii(payload, row, n, path)
    elif kind == "binary":
        need = n * row.itemsize
        if len(payload) < need:
            raise InputError(
                f"Expected {need} bytes of binary point data in {path} ({n} points x "
                f"{row.itemsize} bytes), got {len(payload)}; the file is truncated"
            )
        table = np.frombuffer(payload, dtype=row, count=n)
    elif kind == "binary_compressed":
        table = _pcd_compressed(payload, le, row, n, path)
    else:
        raise InputError(
            f"Expected DATA ascii, binary or binary_compressed in {path}, got {kind!r}"
        )
    return _cloud_from_table(table, uniq, path, width, height, viewpoint)


def _ascii_table(rows: list[str], row: np.dtype, path: Path, what: str) -> NDArray[Any]:
    """Parse whitespace-separated text rows into a structured array of dtype ``row``."""
    n = len(rows)
    table = np.zeros(n, dtype=row)
    widths = [int(np.prod(row[name].shape)) if row[name].shape else 1 for name in row.names]
    n_vals = sum(widths)
    tokens = [ln.split() for ln in rows]
    for i, tok in enumerate(tokens):
        if len(tok) != n_vals:
            raise InputError(
                f"Expected {n_vals} values on every {what} line of {path}, got {len(tok)} on "
                f"{what} line {i + 1}"
            )
    # Fast path: every value through one float64 conversion (exact for floats and for integers
    # below 2**53); 64-bit integer fields are parsed with int() below.
    numeric = None
    if all(row[name].base.itemsize < 8 or row[name].base.kind == "f" for name in row.names):
        try:
            numeric = np.array(tokens, dtype=np.float64).reshape(n, n_vals)
        except ValueError:
            numeric = None  # the slow path names the field at fault
    col = 0
    for name, k in zip(row.names, widths, strict=True):
        dt = row[name]
        base = dt.base
        if numeric is not None:
            vals = numeric[:, col : col + k]
            if base.kind in "iu":
                info = np.iinfo(base)
                bad = ~np.isfinite(vals) | (vals != np.round(vals))
                if np.any(bad):
                    raise InputError(
                        f"Expected {base} numbers in field {name!r} of the {what} data of {path}, "
                        f"got {vals[bad][0]!r}"
                    )
                if n and (vals.min() < info.min or vals.max() > info.max):
                    raise InputError(
                        f"Expected {base} values in field {name!r} of {path}, got values out of "
                        f"range [{vals.min():g}, {vals.max():g}]"
                    )
            with np.errstate(over="ignore", invalid="ignore"):
                table[name] = vals.astype(base).reshape((n, *dt.shape))
            col += k
            continue
        cells = [t[col : col + k] for t in tokens]
        try:
            if base.kind == "f":
                arr = np.array(cells, dtype=np.float64)
                with np.errstate(over="ignore"):
                    conv = arr.astype(base)
            else:
                ints = [[int(v) for v in c] for c in cells]
                info = np.iinfo(base)
                flat = [v for c in ints for v in c]
                if flat and (min(flat) < info.min or max(flat) > info.max):
                    raise InputError(
                        f"Expected {base} values in field {name!r} of {path}, got values out of "
                        f"range [{min(flat)}, {max(flat)}]"
                    )
                conv = np.array(ints, dtype=base)
        except ValueError as exc:
            raise InputError(
                f"Expected {base} numbers in field {name!r} of the {what} data of {path}: {exc}"
            ) from None
        table[name] = conv.reshape((n, *dt.shape))
        col += k
    return table


def _pcd_ascii(payload: bytes, row: np.dtype, n: int, path: Path) -> NDArray[Any]:
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError:
        raise InputError(f"Expected ASCII point data in {path}, got binary bytes") from None
    rows = [ln for ln in text.splitlines() if ln.strip()]
    if len(rows) != n:
        raise InputError(
            f"Expected {n} data lines in {path} (POINTS), got {len(rows)}; the file is truncated "
            "or its header is wrong"
        )
    return _ascii_table(rows, row, path, "point")


def _pcd_compressed(
    payload: bytes,
    le: list[tuple[str, np.dtype, tuple[int, ...]]],
    row: np.dtype,
    n: int,
    path: Path,
) -> NDArray[Any]:
    if len(payload) < 8:
        raise InputError(
            f"Expected the 8-byte size prefix of binary_compressed data in {path}, got "
            f"{len(payload)} bytes; the file is truncated"
        )
    comp_size, raw_size = struct.unpack("<II", payload[:8])
    need = n * row.itemsize
    if raw_size != need:
        raise InputError(
            f"Expected {need} uncompressed bytes in {path} ({n} points x {row.itemsize} bytes), "
            f"the file says {raw_size}"
        )
    if len(payload) - 8 < comp_size:
        raise InputError(
            f"Expected {comp_size} compressed bytes in {path}, got {len(payload) - 8}; the file is "
            "truncated"
        )
    if raw_size > 100 * comp_size + 64:
        raise InputError(
            f"Expected at most {100 * comp_size + 64} bytes from {comp_size} LZF bytes in {path}, "
            f"the file says {raw_size}; the file is corrupt"
        )
    try:
        raw = lzf_decompress(payload[8 : 8 + comp_size], raw_size)
    except InputError as exc:
        raise InputError(f"Cannot decompress the point data of {path}: {exc}") from None
    # Field-by-field layout: all x, then all y, ...
    table = np.zeros(n, dtype=row)
    off = 0
    for name, dt, shp in le:
        k = int(np.prod(shp)) if shp else 1
        nbytes = n * dt.itemsize * k
        table[name] = np.frombuffer(raw, dtype=dt, count=n * k, offset=off).reshape((n, *shp))
        off += nbytes
    return table


def _cloud_from_table(
    table: NDArray[Any],
    names: list[str],
    path: Path,
    width: int,
    height: int,
    viewpoint: NDArray[np.float64] | None = None,
) -> PointCloud:
    missing = [c for c in ("x", "y", "z") if c not in names]
    if missing:
        raise InputError(f"Expected fields x, y, z in {path}, got {names} (missing {missing})")
    for c in ("x", "y", "z"):
        if table.dtype[c].shape != () or table.dtype[c].kind != "f":
            raise InputError(
                f"Expected field {c!r} of {path} as one float per point, got {table.dtype[c]}"
            )
    with np.errstate(invalid="ignore"):  # signalling NaNs in the file
        pts = np.column_stack([table[c].astype(np.float64) for c in ("x", "y", "z")])
    fields = {c: np.array(table[c]) for c in names if c not in ("x", "y", "z")}
    cloud = PointCloud(points=pts.reshape(-1, 3), fields=fields, width=width, height=height)
    if viewpoint is not None:
        cloud.viewpoint = viewpoint
    return cloud


def _field_table(
    points: ArrayLike, fields: dict[str, ArrayLike] | None, dtype: Any
) -> tuple[NDArray[Any], list[tuple[str, np.dtype, tuple[int, ...]]]]:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"Expected points with shape (n_points, 3), got shape {pts.shape}")
    dt = np.dtype(dtype)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise InputError(f"Expected dtype float32 or float64 for point coordinates, got {dt}")
    n = len(pts)
    spec: list[tuple[str, np.dtype, tuple[int, ...]]] = [
        (c, dt.newbyteorder("<"), ()) for c in ("x", "y", "z")
    ]
    cols: dict[str, NDArray[Any]] = {c: pts[:, i].astype(dt) for i, c in enumerate("xyz")}
    for name, values in (fields or {}).items():
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name in cols:
            raise InputError(f"Expected a new field name of letters, digits and '_', got {name!r}")
        arr = np.asarray(values)
        if arr.shape[:1] != (n,) or arr.ndim > 2:
            raise InputError(
                f"Expected field {name!r} with shape (n_points,) or (n_points, count), "
                f"n_points={n}, "
                f"got {arr.shape}"
            )
        if arr.dtype.kind not in "iuf" or arr.dtype.itemsize not in (1, 2, 4, 8):
            raise InputError(f"Expected a numeric field {name!r}, got dtype {arr.dtype}")
        if arr.dtype == np.float16:
            arr = arr.astype(np.float32)
        spec.append((name, arr.dtype.newbyteorder("<"), arr.shape[1:]))
        cols[name] = arr
    table = np.zeros(n, dtype=[(nm, d, s) for nm, d, s in spec])
    for nm, _, _ in spec:
        table[nm] = cols[nm]
    return table, spec


def _fmt_values(col: NDArray[Any]) -> NDArray[Any]:
    """Shortest text that reads back to the same value, per element (object array of str)."""
    flat = col.ravel()
    if col.dtype == np.float32:
        txt = [str(v) for v in flat]  # numpy prints the shortest float32 repr
    elif col.dtype.kind == "f":
        txt = [repr(float(v)) for v in flat]
    else:
        txt = [str(int(v)) for v in flat]
    return np.array(txt, dtype=object).reshape(col.shape)


def write_pcd(
    path: str | os.PathLike[str],
    points: ArrayLike,
    fields: dict[str, ArrayLike] | None = None,
    data: str = "binary_compressed",
    width: int | None = None,
    height: int = 1,
    dtype: Any = np.float32,
    viewpoint: ArrayLike | None = None,
) -> Path:
    """Write a PCD v0.7 file atomically.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)
    fields : dict of str to array-like, shape (n_points,) or (n_points, count), optional
        Extra per-point fields (intensity, label, ...), written with their dtype.
    data : {"binary_compressed", "binary", "ascii"}
    width, height : int
        For organised clouds (row-major, ``width * height == n_points``).
    dtype : float32 or float64
        Type of x, y, z.
    viewpoint : array-like, shape (7,), optional
        tx ty tz qw qx qy qz.
    """
    table, spec = _field_table(points, fields, dtype)
    n = len(table)
    width = n if width is None else int(width)
    if width * int(height) != n:
        raise InputError(f"Expected width x height = n_points, got {width} x {height} != {n}")
    vp = (
        np.array([0, 0, 0, 1, 0, 0, 0], float)
        if viewpoint is None
        else np.asarray(viewpoint, float)
    )
    if vp.shape != (7,):
        raise InputError(
            f"Expected a viewpoint of 7 numbers (tx ty tz qw qx qy qz), got {vp.shape}"
        )
    type_char = {"f": "F", "u": "U", "i": "I"}
    head = [
        "# .PCD v0.7 - Point Cloud Data file format",
        "VERSION 0.7",
        "FIELDS " + " ".join(nm for nm, _, _ in spec),
        "SIZE " + " ".join(str(d.itemsize) for _, d, _ in spec),
        "TYPE " + " ".join(type_char[d.kind] for _, d, _ in spec),
        "COUNT " + " ".join(str(int(np.prod(s)) if s else 1) for _, _, s in spec),
        f"WIDTH {width}",
        f"HEIGHT {int(height)}",
        "VIEWPOINT " + " ".join(repr(float(v)) for v in vp),
        f"POINTS {n}",
        f"DATA {data}",
    ]
    header = ("\n".join(head) + "\n").encode("ascii")
    if data == "ascii":
        lines = []
        if n:
            cols = [_fmt_values(table[nm]).reshape(n, -1) for nm, _, _ in spec]
            lines = [" ".join(r) for r in np.hstack(cols).tolist()]
        body = ("\n".join(lines) + ("\n" if lines else "")).encode("ascii")
    elif data == "binary":
        body = table.tobytes()
    elif data == "binary_compressed":
        raw = b"".join(np.ascontiguousarray(table[nm]).tobytes() for nm, _, _ in spec)
        comp = lzf_compress(raw)
        body = struct.pack("<II", len(comp), len(raw)) + comp
    else:
        raise InputError(f"Expected data 'ascii', 'binary' or 'binary_compressed', got {data!r}")
    return atomic_write_bytes(path, header + body)


# ----------------------------------------------------------------------------------------------
# PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
              "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip


def read_ply(path: str | os.PathLike[str]) -> PointCloud:
    """Read the vertices of a PLY file (ascii, binary_little_endian or binary_big_endian).

    Faces and other elements are skipped. Vertex properties other than x, y, z go to
    ``cloud.fields``.
    """
    path = Path(path)
    data = _read_bytes(path, "PLY")
    if not data.startswith(b"ply"):
        raise InputError(
            f"Expected a PLY file starting with 'ply' in {path}, got {data[:8]!r}; "
            "this is not a PLY file"
        )
    lines, body = _header_lines(data, path, "PLY", b"end_header")
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str, str | None]]]] = []
    for line in lines[1:]:
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info", "end_header"):
            continue
        if parts[0] == "format":
            if len(parts) < 2 or parts[1] not in (
                "ascii",
                "binary_little_endian",
                "binary_big_endian",
            ):
                raise InputError(
                    f"Expected a PLY format ascii or binary_*_endian in {path}, got {line!r}"
                )
            fmt = parts[1]
        elif parts[0] == "element":
            if len(parts) != 3:
                raise InputError(f"Expected 'element NAME COUNT' in {path}, got {line!r}")
            elements.append((parts[1], _int_field(parts[2], "element count", path), []))
        elif parts[0] == "property":
            if not elements:
                raise InputError(f"Expected an element before {line!r} in {path}")
            if len(parts) == 3 and parts[1] in _PLY_TYPES:
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]], None))
            elif (
                len(parts) == 5
                and parts[1] == "list"
                and parts[2] in _PLY_TYPES
                and parts[3] in _PLY_TYPES
            ):
                elements[-1][2].append((parts[4], _PLY_TYPES[parts[3]], _PLY_TYPES[parts[2]]))
            else:
                raise InputError(f"Expected a PLY property of a known type in {path}, got {line!r}")
        else:
            raise InputError(f"Unexpected PLY header line {line!r} in {path}")
    if fmt is None:
        raise InputError(f"Expected a 'format' line in the PLY header of {path}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputError(f"Expected an 'element vertex' in {path}, got elements {names}")
    payload = data[body:]
    if fmt == "ascii":
        return _ply_ascii(payload, elements, path)
    order = "<" if fmt == "binary_little_endian" else ">"
    off = 0
    for name, count, props in elements:
        if any(p[2] is not None for p in props):
            if name == "vertex":
                raise InputError(f"Expected fixed-size vertex properties in {path}, got a list")
            raise InputError(
                f"Cannot skip element {name!r} with list properties before the vertices in {path}"
            )
        dt = np.dtype([(p[0], order + p[1]) for p in props])
        if name == "vertex":
            need = count * dt.itemsize
            if len(payload) - off < need:
                raise InputError(
                    f"Expected {need} bytes of vertex data in {path} ({count} vertices x "
                    f"{dt.itemsize} bytes), got {len(payload) - off}; the file is truncated"
                )
            table = np.frombuffer(payload, dtype=dt, count=count, offset=off)
            return _cloud_from_table(table, list(dt.names), path, count, 1)
        off += count * dt.itemsize
        if off > len(payload):
            raise InputError(
                f"Expected element {name!r} of {count} rows in {path}; the file is truncated"
            )
    raise AssertionError("unreachable")  # pragma: no cover


def _ply_ascii(
    payload: bytes, elements: list[tuple[str, int, list[tuple[str, str, str | None]]]], path: Path
) -> PointCloud:
    try:
        rows = [ln for ln in payload.decode("ascii").splitlines() if ln.strip()]
    except UnicodeDecodeError:
        raise InputError(f"Expected ASCII vertex data in {path}, got binary bytes") from None
    start = 0
    for name, count, props in elements:
        if name != "vertex":
            start += count
            continue
        if len(rows) < start + count:
            raise InputError(
                f"Expected {count} vertex lines in {path}, got {max(len(rows) - start, 0)}; "
                "the file "
                "is truncated"
            )
        if any(p[2] is not None for p in props):
            raise InputError(f"Expected fixed-size vertex properties in {path}, got a list")
        dt = np.dtype([(p[0], p[1]) for p in props])
        table = _ascii_table(rows[start : start + count], dt, path, "vertex")
        return _cloud_from_table(table, list(dt.names), path, count, 1)
    raise AssertionError("unreachable")  # pragma: no cover


def write_ply(
    path: str | os.PathLike[str],
    points: ArrayLike,
    fields: dict[str, ArrayLike] | None = None,
    binary: bool = True,
    dtype: Any = np.float32,
) -> Path:
    """Write points (and extra scalar vertex properties) as a PLY file, atomically.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)
    fields : dict of str to array-like, shape (n_points,), optional
    binary : bool
        binary_little_endian (default) or ascii.
    dtype : float32 or float64
    """
    table, spec = _field_table(points, fields, dtype)
    for nm, d, s in spec:
        if s:
            raise InputError(f"Expected scalar PLY properties, got field {nm!r} with shape {s}")
        if d.str[1:] not in _PLY_NAMES:
            raise InputError(
                f"Expected a PLY property type for field {nm!r}, got {d} (no 64-bit ints)"
            )
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
            "comment written by artimodel", f"element vertex {len(table)}"]  # fmt: skip
    head += [f"property {_PLY_NAMES[d.str[1:]]} {nm}" for nm, d, _ in spec]
    head.append("end_header")
    header = ("\n".join(head) + "\n").encode("ascii")
    if binary:
        body = table.tobytes()
    else:
        lines = []
        if len(table):
            cols = [_fmt_values(table[nm]).reshape(len(table), 1) for nm, _, _ in spec]
            lines = [" ".join(r) for r in np.hstack(cols).tolist()]
        body = ("\n".join(lines) + ("\n" if lines else "")).encode("ascii")
    return atomic_write_bytes(path, header + body)


def read_point_cloud(path: str | os.PathLike[str]) -> PointCloud:
    """Read a .pcd or .ply file (chosen by the file's suffix)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        return read_pcd(path)
    if suffix == ".ply":
        return read_ply(path)
    raise InputError(f"Expected a point-cloud file ending in .pcd or .ply, got {path}")


def write_point_cloud(path: str | os.PathLike[str], points: ArrayLike, **kwargs: Any) -> Path:
    """Write a .pcd or .ply file (chosen by the file's suffix); keyword arguments as
    :func:`write_pcd` / :func:`write_ply`."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        return write_pcd(path, points, **kwargs)
    if suffix == ".ply":
        return write_ply(path, points, **kwargs)
    raise InputError(f"Expected a point-cloud file ending in .pcd or .ply, got {path}")

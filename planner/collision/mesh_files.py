"""Mesh and point-cloud files, checked before anything reads them.

A PLY is read with ``plyfile`` once its header has been checked: known format and property
types, element counts within bounds and within what the file's size can hold, so a header
that announces 10^9 vertices costs nothing; then every face index is checked against the
vertex count (open3d's own PLY reader crashes the process on an index out of range). A PCD's
header is checked the same way before open3d reads it. Other formats (OBJ, STL, OFF, glTF)
are bounded in size and read with open3d, which refuses their bad indices itself.

Every problem is a :class:`~planner.errors.ConfigError` naming the file and what is wrong.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..model.config_fields import existing_file

__all__ = ["read_mesh", "read_point_cloud", "open3d_module", "MAX_VERTICES", "MAX_FACES", "MAX_MESH_FILE_BYTES"]

MAX_VERTICES = 5_000_000  # vertices or points in one file: far above any obstacle a planner needs
MAX_FACES = 10_000_000
MAX_MESH_FILE_BYTES = 512 << 20
_MAX_HEADER_BYTES = 1 << 16
_PLY_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
              "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
_PCD_SIZES = (1, 2, 4, 8)


def open3d_module() -> Any:
    """open3d, imported on first use (it takes a second) and typed loosely (its stubs are strict)."""
    import open3d

    return open3d


def _bounded(path: Path, expected: str) -> tuple[Path, int]:
    p = existing_file(path, expected)
    size = p.stat().st_size
    if size > MAX_MESH_FILE_BYTES:
        raise ConfigError(p, "<file>", f"{expected} of at most {MAX_MESH_FILE_BYTES >> 20} MiB", f"{size} bytes")
    return p, size


def _header(p: Path, end: bytes, what: str) -> tuple[list[str], int]:
    """The header's lines (ASCII) and its length in bytes, up to and including the line ``end``."""
    with p.open("rb") as fh:
        head = fh.read(_MAX_HEADER_BYTES)
    lines: list[str] = []
    offset = 0
    for raw in head.splitlines(keepends=True):
        offset += len(raw)
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise ConfigError(p, f"<header line {len(lines) + 1}>", f"a {what} header in ASCII",
                              repr(raw[:40])) from None
        lines.append(line)
        if line.split()[:1] == [end.decode()]:
            return lines, offset
    raise ConfigError(p, "<header>", f"a {what} header ending in '{end.decode()}' within "
                      f"{_MAX_HEADER_BYTES >> 10} KiB", "not found")


def _count(p: Path, field: str, token: str, bound: int) -> int:
    if not (token.isascii() and token.isdigit()):
        raise ConfigError(p, field, "a whole number", repr(token))
    n = int(token)
    if n > bound:
        raise ConfigError(p, field, f"at most {bound:,}", f"{n:,}")
    return n


def _check_ply_header(p: Path, size: int) -> dict[str, int]:
    """Element name -> count, once the header and the counts are checked against the file's size."""
    lines, body = _header(p, b"end_header", "PLY")
    if lines[0] != "ply":
        raise ConfigError(p, "<header line 1>", "'ply'", repr(lines[0][:40]))
    fmt = ""
    elements: list[tuple[str, int, int, int]] = []  # name, count, fixed bytes per record, list properties
    for k, line in enumerate(lines[1:-1], start=2):
        words = line.split()
        where = f"<header line {k}>"
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _PLY_FORMATS:
                raise ConfigError(p, where, "format " + " | ".join(_PLY_FORMATS) + " 1.0", line[:60])
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3:
                raise ConfigError(p, where, "element NAME COUNT", line[:60])
            bound = MAX_FACES if words[1] == "face" else MAX_VERTICES
            elements.append((words[1], _count(p, f"{where} element {words[1]}", words[2], bound), 0, 0))
        elif words[0] == "property":
            if not elements:
                raise ConfigError(p, where, "a property after its element", line[:60])
            name, n, fixed, lists = elements[-1]
            types = words[2:4] if len(words) == 5 and words[1] == "list" else words[1:2]
            if len(words) not in (3, 5) or any(t not in _PLY_SIZES for t in types):
                raise ConfigError(p, where, "property TYPE NAME or property list COUNT_TYPE ITEM_TYPE NAME, with types "
                                  + ", ".join(sorted(_PLY_SIZES)), line[:60])
            elements[-1] = (name, n, fixed + _PLY_SIZES[types[0]], lists + (len(words) == 5))
        else:
            raise ConfigError(p, where, "format, element, property or comment", line[:60])
    if not fmt:
        raise ConfigError(p, "<header>", "a format line", "none")
    remaining = size - body
    if fmt == "ascii":
        with p.open("rb") as fh:
            fh.seek(body)
            records = sum(1 for line in fh if line.strip())
        need = sum(n for _, n, _, _ in elements)
        if need > records:
            raise ConfigError(p, "<body>", f"the {need:,} records the header announces", f"{records:,} lines")
    else:
        need = sum(n * fixed for _, n, fixed, _ in elements)  # list properties: at least their count
        if need > remaining:
            raise ConfigError(p, "<body>", f"at least {need:,} bytes for the elements the header announces",
                              f"{remaining:,} bytes")
    return {name: n for name, n, _, _ in elements}


def _read_ply(p: Path, size: int, faces_needed: bool) -> tuple[np.ndarray, np.ndarray]:
    import plyfile

    counts = _check_ply_header(p, size)
    if counts.get("vertex", 0) == 0:
        raise ConfigError(p, "element vertex", "at least one vertex", "none")
    try:
        data = plyfile.PlyData.read(str(p))
    except (plyfile.PlyParseError, ValueError, IndexError, EOFError, OSError) as exc:
        raise ConfigError(p, "<body>", "PLY elements as the header describes them", str(exc)[:120]) from None
    vertex = data["vertex"]
    names = vertex.data.dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise ConfigError(p, "element vertex", "properties x, y and z", ", ".join(names) or "none")
    vertices = np.stack([np.asarray(vertex[c], dtype=float) for c in "xyz"], axis=1)
    if not np.isfinite(vertices).all():
        raise ConfigError(p, "element vertex", "finite coordinates", "NaN or inf")
    if not faces_needed:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    if "face" not in counts:
        raise ConfigError(p, "element face", "faces (a mesh; a point cloud goes in a pointcloud obstacle)", "none")
    face = data["face"]
    key = next((k for k in ("vertex_indices", "vertex_index") if k in (face.data.dtype.names or ())), None)
    if key is None:
        raise ConfigError(p, "element face", "a list property vertex_indices", ", ".join(face.data.dtype.names or ()))
    n_v = len(vertices)
    polys = face[key]
    lengths = np.fromiter((len(f) for f in polys), dtype=np.int64, count=len(polys))
    if len(polys) and (lengths == 3).all():  # all triangles (the usual case): checked at once
        tri = np.stack([np.asarray(f, dtype=np.int64) for f in polys])
        bad_rows = np.flatnonzero(((tri < 0) | (tri >= n_v)).any(axis=1))
        if bad_rows.size == 0:
            return vertices, tri
    triangles: list[np.ndarray] = []
    for k, poly in enumerate(polys):
        idx = np.asarray(poly, dtype=np.int64)
        if idx.size < 3:
            raise ConfigError(p, f"face[{k}]", "at least 3 vertex indices", str(idx.tolist()))
        if idx.min() < 0 or idx.max() >= n_v:
            bad = int(idx[(idx < 0) | (idx >= n_v)][0])
            raise ConfigError(p, f"face[{k}]", f"vertex indices in [0, {n_v - 1}]", str(bad))
        triangles.extend(np.stack([np.full(idx.size - 2, idx[0]), idx[1:-1], idx[2:]], axis=1))  # a fan
    return vertices, np.asarray(triangles, dtype=np.int64).reshape(-1, 3)


def _check_pcd_header(p: Path, size: int) -> None:
    lines, body = _header(p, b"DATA", "PCD")
    fields: dict[str, list[str]] = {}
    for line in lines:
        words = line.split()
        if words and not words[0].startswith("#"):
            fields[words[0].upper()] = words[1:]
    points = _count(p, "POINTS", (fields.get("POINTS") or ["?"])[0], MAX_VERTICES)
    names = fields.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(names):
        raise ConfigError(p, "FIELDS", "x, y and z among the fields", " ".join(names) or "none")
    sizes, counts = fields.get("SIZE", []), fields.get("COUNT", ["1"] * len(names))
    if len(sizes) != len(names) or len(counts) != len(names) or any(s not in ("1", "2", "4", "8") for s in sizes) \
            or any(not (c.isascii() and c.isdigit()) for c in counts):
        raise ConfigError(p, "SIZE", "one size (1, 2, 4 or 8) and one count per field", " ".join(sizes))
    record = sum(int(s) * int(c) for s, c in zip(sizes, counts, strict=True))
    data = (fields.get("DATA") or ["?"])[0].lower()
    if data == "binary" and points * record > size - body:
        raise ConfigError(p, "POINTS", f"no more points than the file holds ({(size - body) // max(record, 1):,})",
                          f"{points:,}")
    if data not in ("ascii", "binary", "binary_compressed"):
        raise ConfigError(p, "DATA", "ascii, binary or binary_compressed", data)


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of a mesh file, checked (see the module's text); may be empty for a
    format open3d reads but finds nothing in."""
    p, size = _bounded(Path(path), "a mesh file")
    if p.suffix.lower() == ".ply":
        return _read_ply(p, size, faces_needed=True)
    mesh = open3d_module().io.read_triangle_mesh(str(p))
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.triangles, dtype=np.int64)


def read_point_cloud(path: str | Path) -> np.ndarray:
    """Points (n, 3) of a point-cloud file (PLY, PCD, XYZ, PTS), checked (see the module's text)."""
    p, size = _bounded(Path(path), "a point-cloud file")
    if p.suffix.lower() == ".ply":
        return _read_ply(p, size, faces_needed=False)[0]
    if p.suffix.lower() == ".pcd":
        _check_pcd_header(p, size)
    cloud = open3d_module().io.read_point_cloud(str(p))
    points = np.asarray(cloud.points, dtype=float)
    if len(points) > MAX_VERTICES:
        raise ConfigError(p, "<points>", f"at most {MAX_VERTICES:,} points", f"{len(points):,}")
    return points

"""A reader for flax's msgpack checkpoints (``flax.serialization.to_bytes``) without JAX.

Flax writes a msgpack map of nested maps whose leaves are arrays stored as msgpack extension
type 1: a packed ``[shape, dtype_name, raw_bytes]`` triple. This module decodes exactly the
msgpack subset that appears in such files (maps, arrays, strings, binaries, integers, floats,
booleans, nil and extensions) into nested dicts of numpy arrays. It exists so that the authors'
published weights load with numpy alone (no ``msgpack`` or ``flax`` dependency).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

_EXT_NDARRAY = 1  # flax.serialization._MsgpackExtType.ndarray
_EXT_NATIVE_COMPLEX = 2
_EXT_NPSCALAR = 3


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = memoryview(data)
        self.pos = 0

    def take(self, n: int) -> memoryview:
        if self.pos + n > len(self.data):
            raise ValueError(f"data: truncated msgpack (needs {n} bytes at offset {self.pos})")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str) -> Any:
        return struct.unpack(fmt, self.take(struct.calcsize(fmt)))[0]

    def read(self) -> Any:
        b = self.take(1)[0]
        if b <= 0x7F:
            return b
        if b >= 0xE0:
            return b - 0x100
        if 0x80 <= b <= 0x8F:
            return self.read_map(b & 0x0F)
        if 0x90 <= b <= 0x9F:
            return [self.read() for _ in range(b & 0x0F)]
        if 0xA0 <= b <= 0xBF:
            return str(self.take(b & 0x1F), "utf-8")
        simple = {0xC0: None, 0xC2: False, 0xC3: True}
        if b in simple:
            return simple[b]
        sized = {
            0xC4: ("bin", ">B"),
            0xC5: ("bin", ">H"),
            0xC6: ("bin", ">I"),
            0xD9: ("str", ">B"),
            0xDA: ("str", ">H"),
            0xDB: ("str", ">I"),
            0xDC: ("array", ">H"),
            0xDD: ("array", ">I"),
            0xDE: ("map", ">H"),
            0xDF: ("map", ">I"),
            0xC7: ("ext", ">B"),
            0xC8: ("ext", ">H"),
            0xC9: ("ext", ">I"),
        }
        if b in sized:
            kind, fmt = sized[b]
            n = self.unpack(fmt)
            if kind == "bin":
                return bytes(self.take(n))
            if kind == "str":
                return str(self.take(n), "utf-8")
            if kind == "array":
                return [self.read() for _ in range(n)]
            if kind == "map":
                return self.read_map(n)
            code = self.unpack(">b")
            return _ext(code, bytes(self.take(n)))
        fixext = {0xD4: 1, 0xD5: 2, 0xD6: 4, 0xD7: 8, 0xD8: 16}
        if b in fixext:
            code = self.unpack(">b")
            return _ext(code, bytes(self.take(fixext[b])))
        numbers = {
            0xCA: ">f",
            0xCB: ">d",
            0xCC: ">B",
            0xCD: ">H",
            0xCE: ">I",
            0xCF: ">Q",
            0xD0: ">b",
            0xD1: ">h",
            0xD2: ">i",
            0xD3: ">q",
        }
        if b in numbers:
            return self.unpack(numbers[b])
        raise ValueError(f"data: unsupported msgpack type byte 0x{b:02x} at offset {self.pos - 1}")

    def read_map(self, n: int) -> dict:
        out = {}
        for _ in range(n):
            key = self.read()
            out[key] = self.read()
        return out


def _ext(code: int, payload: bytes) -> Any:
    if code == _EXT_NDARRAY:
        shape, dtype, buffer = loads(payload)
        return np.frombuffer(buffer, dtype=np.dtype(dtype)).reshape(shape).copy()
    if code == _EXT_NPSCALAR:
        dtype, buffer = loads(payload)
        return np.frombuffer(buffer, dtype=np.dtype(dtype))[0]
    if code == _EXT_NATIVE_COMPLEX:
        real, imag = loads(payload)
        return complex(real, imag)
    raise ValueError(f"data: unknown msgpack extension type {code}")


def loads(data: bytes) -> Any:
    """Decodes one msgpack object (flax arrays become numpy arrays)."""
    reader = _Reader(data)
    out = reader.read()
    if reader.pos != len(reader.data):
        raise ValueError(f"data: {len(reader.data) - reader.pos} trailing bytes after the object")
    return out


def load_flax_msgpack(path: str) -> dict:
    """The nested dict of numpy arrays stored in a flax ``.msgpack`` checkpoint file."""
    with open(path, "rb") as f:
        return loads(f.read())

"""Reading flax's msgpack checkpoints (``flax.serialization.to_bytes``) without JAX.

Flax writes a msgpack map of nested maps whose leaves are arrays stored as msgpack extension
type 1, a packed ``[shape, dtype_name, raw_bytes]`` triple (type 3: a numpy scalar, type 2: a
complex number); ``msgpack`` decodes the file and :func:`_ext_hook` turns those into numpy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rad_envs._extras import require

msgpack = require("msgpack", "torchrl", "reading flax checkpoints")

_EXT_NDARRAY = 1  # flax.serialization._MsgpackExtType.ndarray
_EXT_NATIVE_COMPLEX = 2
_EXT_NPSCALAR = 3


def _ext_hook(code: int, payload: bytes) -> Any:
    if code == _EXT_NDARRAY:
        shape, dtype, buffer = msgpack.unpackb(payload)
        return np.frombuffer(buffer, dtype=np.dtype(dtype)).reshape(shape).copy()
    if code == _EXT_NPSCALAR:
        dtype, buffer = msgpack.unpackb(payload)
        return np.frombuffer(buffer, dtype=np.dtype(dtype))[0]
    if code == _EXT_NATIVE_COMPLEX:
        real, imag = msgpack.unpackb(payload)
        return complex(real, imag)
    raise ValueError(f"data: unknown msgpack extension type {code}")


def load_flax_msgpack(path: str) -> dict:
    """The nested dict of numpy arrays stored in a flax ``.msgpack`` checkpoint file.

    Raises:
        ValueError: the file is not a msgpack object (truncated, trailing bytes, bad data).
    """
    with open(path, "rb") as f:
        data = f.read()
    try:
        return msgpack.unpackb(data, ext_hook=_ext_hook, strict_map_key=False)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as e:
        raise ValueError(f"{path}: not a flax msgpack checkpoint ({e})") from None

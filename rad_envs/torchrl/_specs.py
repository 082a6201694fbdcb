"""torchrl specs built from rad_envs' Gymnasium spaces (the one source of shapes and dtypes)."""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from torchrl.data import Binary, Bounded, Categorical, Composite, TensorSpec

_DTYPES = {
    np.dtype(np.uint8): torch.uint8,
    np.dtype(np.int8): torch.int8,
    np.dtype(np.int64): torch.int64,
    np.dtype(np.int32): torch.int32,
    np.dtype(np.float32): torch.float32,
    np.dtype(np.bool_): torch.bool,
}


def spec_from_space(
    space: spaces.Space, batch: tuple[int, ...] = (), device: torch.device | str = "cpu"
) -> TensorSpec:
    """The torchrl spec of a Gymnasium space, with leading ``batch`` dims.

    Supports the spaces rad_envs uses: ``Dict`` (→ ``Composite``), ``Box`` (→ ``Bounded``, or
    ``Binary`` for booleans) and ``Discrete`` (→ ``Categorical``).
    """
    if isinstance(space, spaces.Dict):
        return Composite(
            {k: spec_from_space(v, batch, device) for k, v in space.spaces.items()},
            shape=batch,
            device=device,
        )
    if isinstance(space, spaces.Box):
        shape = (*batch, *space.shape)
        dtype = _DTYPES[space.dtype]
        if dtype is torch.bool:
            return Binary(
                n=space.shape[-1] if space.shape else 1,
                shape=shape,
                device=device,
                dtype=torch.bool,
            )
        low = torch.as_tensor(np.broadcast_to(space.low, space.shape).copy())
        high = torch.as_tensor(np.broadcast_to(space.high, space.shape).copy())
        return Bounded(
            low.expand(shape).to(dtype),
            high.expand(shape).to(dtype),
            shape,
            device=device,
            dtype=dtype,
        )
    if isinstance(space, spaces.Discrete):
        return Categorical(int(space.n), shape=batch, device=device, dtype=torch.int64)
    raise TypeError(f"space: no torchrl spec for {type(space).__name__}")

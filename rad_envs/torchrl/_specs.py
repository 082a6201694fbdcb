"""torchrl specs built from rad_envs' Gymnasium spaces (the one source of shapes and dtypes)."""

from __future__ import annotations

from typing import Any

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


def actions_of(tensordict: Any, key: str | tuple[str, ...], shape: tuple[int, ...]) -> np.ndarray:
    """The integer actions under ``key`` of a step's ``tensordict`` as int64 ``shape`` (numpy).

    Raises:
        ValueError: no entry ``key``, or one of another size than ``shape``.
        TypeError: float or bool actions.
    """
    actions = tensordict.get(key, None)
    if actions is None:
        raise ValueError(
            f"action: the step's tensordict has no {key!r} entry (env.rand_action(td) or a "
            "policy writes it)"
        )
    if not isinstance(actions, torch.Tensor):
        raise TypeError(f"action: expected a tensor under {key!r}, got {type(actions).__name__}")
    if actions.dtype.is_floating_point or actions.dtype == torch.bool:
        raise TypeError(f"action: expected integer actions, got dtype {actions.dtype}")
    if actions.numel() != int(np.prod(shape)):
        raise ValueError(
            f"action: expected {int(np.prod(shape))} actions (shape {tuple(shape)}), got shape "
            f"{tuple(actions.shape)}"
        )
    return actions.reshape(shape).to("cpu", torch.int64).numpy()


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

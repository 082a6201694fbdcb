"""torchrl adapters of rad_envs: native batched ``EnvBase`` envs, the RAD encoder, pretraining and
the embedding transform. Needs the ``torchrl`` extra: ``pip install 'rad_envs[torchrl]'``.
"""  # noqa: D205

import importlib.util

if importlib.util.find_spec("torchrl") is None:  # pragma: no cover - depends on the environment
    raise ImportError("rad_envs.torchrl needs torchrl: pip install 'rad_envs[torchrl]'")

from rad_envs.torchrl.buttons_rooms import ButtonsRoomsTorchEnv as ButtonsRoomsTorchEnv  # noqa: E402

# The encoder and the embedding transform.
from rad_envs.torchrl.embedding import (  # noqa: E402, F401
    EmbeddingCache,
    RadEmbedding,
    RadEmbeddingVectorWrapper,
    RadEmbeddingWrapper,
)
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402, F401

"""torchrl adapters of rad_envs: native batched ``EnvBase`` envs, the trainable RAD encoder and
the embedding transform. Needs the ``torchrl`` extra: ``pip install 'rad_envs[torchrl]'``.
"""  # noqa: D205

import importlib.util

if importlib.util.find_spec("torchrl") is None:  # pragma: no cover - depends on the environment
    raise ImportError("rad_envs.torchrl needs torchrl: pip install 'rad_envs[torchrl]'")

# The encoder and the embedding transform (the cache is rad_envs.embedding's, shared with the
# Gymnasium wrappers there).
from rad_envs.embedding import EmbeddingCache  # noqa: E402, F401
from rad_envs.torchrl.buttons_rooms import ButtonsRoomsTorchEnv as ButtonsRoomsTorchEnv  # noqa: E402
from rad_envs.torchrl.embedding import RadEmbedding  # noqa: E402, F401
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402, F401

"""RAD embeddings without torch: the shipped encoders on numpy, an exact cache, Gymnasium wrappers.

Needs only the core install (numpy, Gymnasium) and ``safetensors``; the encoder runs in the
Rust kernel. torchrl's :class:`~rad_envs.torchrl.RadEmbedding` uses the same
:class:`EmbeddingCache`, so a cache shared by both gives both identical embeddings.

Examples:
    >>> import gymnasium as gym
    >>> from rad_envs.embedding import RadEmbeddingWrapper
    >>> env = RadEmbeddingWrapper(gym.make("RadLetter-v0"))
    >>> obs, _ = env.reset(seed=0)
    >>> obs["task"].shape, env.cache.encoder.name
    ((32,), 'rad-12')
"""

from rad_envs.embedding.cache import Embedder, EmbeddingCache
from rad_envs.embedding.encoder import (
    DEFAULT,
    SHIPPED,
    TASK_KEYS,
    Encoder,
    EncoderConfig,
    no_encoder_message,
)
from rad_envs.embedding.wrappers import (
    RadEmbeddingVectorWrapper,
    RadEmbeddingWrapper,
    TaskEmbedding,
)

__all__ = [
    "DEFAULT",
    "SHIPPED",
    "TASK_KEYS",
    "Embedder",
    "EmbeddingCache",
    "Encoder",
    "EncoderConfig",
    "RadEmbeddingVectorWrapper",
    "RadEmbeddingWrapper",
    "TaskEmbedding",
    "no_encoder_message",
]

"""Task embeddings of a trainable RAD encoder inside a policy (the end-to-end modes)."""

from __future__ import annotations

from typing import Any

import torch

from rad_envs.batch import DFABatch
from rad_envs.embedding import EmbeddingCache
from rad_envs.embedding.encoder import conjunction_arrays, is_conjunction
from rad_envs.torchrl.encoder import RadEncoder, task_arrays


class CachedEmbedding:
    """Embeddings ``float32 [*batch, dim]`` of a ``"task"`` sub-tensordict by ``encoder``.

    With gradients enabled they go through the encoder (so the loss trains it); without (in
    collection and evaluation) they come from an exact cache, emptied whenever the weights
    change (:meth:`RadEncoder.fingerprint`), so each distinct DFA is embedded once per update.

    A conjunction task (a sub-tensordict with ``n_conjuncts`` as well, from a compositional
    sampler) is embedded as a :class:`~rad_envs.CDFABatch`, read out at the encoder's AND node,
    on both paths; an encoder without AND node embeds only conjunctions of at most one
    conjunct (``ValueError`` else).
    """

    def __init__(self, encoder: RadEncoder) -> None:
        self.encoder = encoder
        self.cache = EmbeddingCache(encoder)
        self._key: tuple | None = None

    def __call__(self, task: Any) -> torch.Tensor:
        """See the class docstring."""
        if is_conjunction(task):
            batch, lead = conjunction_arrays(task, self.encoder.n_tokens)
        else:
            t, a, n, lead = task_arrays(task, self.encoder.n_tokens)
            batch = DFABatch(t, a, n)
        if torch.is_grad_enabled():
            z = self.encoder.embed_batch(batch)  # a CDFABatch: embed_conjunctions
        else:
            key = self.encoder.fingerprint()
            if key != self._key:
                self.cache.clear()
                self._key = key
            z = torch.from_numpy(self.cache(batch))
        return z.reshape(*lead, -1)

    def __getstate__(self) -> dict[str, Any]:
        # A copy (a collector's worker) starts with an empty cache of its own.
        state = self.__dict__.copy()
        state["_key"] = None
        return state

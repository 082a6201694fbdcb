"""rad_envs: fast DFA tasks, environments and RAD embeddings for automata-conditioned RL.

The core is written in Rust (``rad_envs._core``); this package is its Python face:

- :class:`DFA`: canonical minimisation, progression, products, bisimilarity, shortest words;
- samplers of task DFAs (:class:`RADSampler` and the paper's other task classes);
- :class:`DFABatch`: padded batches of DFAs stepped and featurised in Rust;
- :class:`CDFA`: conjunctions of DFAs kept as their conjuncts, with their batches and samplers
  (:mod:`rad_envs.compositional`).

Adapters for other libraries live in subpackages named after them and are never imported here.
"""

from rad_envs._core import DFA, __version__
from rad_envs.batch import DFABatch
from rad_envs.compositional import (
    CDFA,
    CDFABatch,
    CompositionalParitySampler,
    CompositionalRADSampler,
    CompositionalReachAvoidRedemptionSampler,
    CompositionalReachAvoidSampler,
    CompositionalReachSampler,
    CompositionalSampler,
)
from rad_envs.registration import register_envs
from rad_envs.samplers import (
    ListSampler,
    MixtureSampler,
    ParitySampler,
    RADSampler,
    ReachAvoidRedemptionSampler,
    ReachAvoidSampler,
    ReachSampler,
    Sampler,
)

register_envs()

__all__ = [
    "CDFA",
    "CDFABatch",
    "CompositionalParitySampler",
    "CompositionalRADSampler",
    "CompositionalReachAvoidRedemptionSampler",
    "CompositionalReachAvoidSampler",
    "CompositionalReachSampler",
    "CompositionalSampler",
    "DFA",
    "DFABatch",
    "ListSampler",
    "MixtureSampler",
    "ParitySampler",
    "RADSampler",
    "ReachAvoidRedemptionSampler",
    "ReachAvoidSampler",
    "ReachSampler",
    "Sampler",
    "__version__",
]

"""Headless rerun recordings of rad_envs episodes (the ``rerun`` extra).

Everything an episode shows is written to an ``.rrd`` file that ``rerun file.rrd`` opens later;
no viewer, display or network is needed while recording:

- :func:`record`: run a policy (random, any callable, or a torchrl actor) for some episodes of
  any rad_envs env and write them to a file (also ``rad-envs record`` on the command line);
- :class:`RerunRecorder`: a Gymnasium wrapper recording every episode of a single env;
- :class:`RerunVectorRecorder`: a Gymnasium vector wrapper recording one env of a batch;
- :class:`RerunParallelRecorder`: a PettingZoo parallel wrapper recording every agent.

What is logged and where (entity paths, timelines) is described in :mod:`rad_envs.rerun.log`;
how an env's state becomes a picture, in :mod:`rad_envs.rerun.adapters`. Nothing here is
imported by ``import rad_envs``: an unrecorded training loop pays nothing.
"""

try:
    import rerun  # noqa: F401
except ImportError as e:
    raise ImportError(
        "rad_envs.rerun needs the rerun SDK (rerun-sdk 0.41): pip install 'rad_envs[rerun]'"
    ) from e

from rad_envs.rerun.adapters import Adapter, adapter_for  # noqa: E402
from rad_envs.rerun.log import Recording  # noqa: E402
from rad_envs.rerun.record import EpisodeSummary, make_env, record, resolve_policy  # noqa: E402
from rad_envs.rerun.wrappers import (  # noqa: E402
    RerunParallelRecorder,
    RerunRecorder,
    RerunVectorRecorder,
)

__all__ = [
    "Adapter",
    "EpisodeSummary",
    "Recording",
    "RerunParallelRecorder",
    "RerunRecorder",
    "RerunVectorRecorder",
    "adapter_for",
    "make_env",
    "record",
    "resolve_policy",
]

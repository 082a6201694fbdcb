"""PettingZoo environments of rad_envs. Needs the ``pettingzoo`` extra."""

import importlib.util

if importlib.util.find_spec("pettingzoo") is None:  # pragma: no cover - depends on the environment
    raise ImportError("rad_envs.pettingzoo needs pettingzoo: pip install 'rad_envs[pettingzoo]'")

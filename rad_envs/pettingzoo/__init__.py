"""PettingZoo environments of rad_envs. Needs the ``pettingzoo`` extra."""

import importlib.util

if importlib.util.find_spec("pettingzoo") is None:  # pragma: no cover - depends on the environment
    raise ImportError("rad_envs.pettingzoo needs pettingzoo: pip install 'rad_envs[pettingzoo]'")

from rad_envs.registration import register_pettingzoo_envs  # noqa: E402

register_pettingzoo_envs()

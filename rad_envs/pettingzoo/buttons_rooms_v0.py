"""``buttons_rooms_v0``: the versioned PettingZoo alias of :mod:`rad_envs.pettingzoo.buttons_rooms`.

Examples:
    >>> from rad_envs.pettingzoo import buttons_rooms_v0
    >>> par = buttons_rooms_v0.parallel_env(layout="2rooms_2agents")
    >>> obs, infos = par.reset(seed=0)
    >>> sorted(obs), obs["agent_0"]["grid"].shape
    (['agent_0', 'agent_1'], (17, 9, 9))
"""

from rad_envs.pettingzoo.buttons_rooms import ButtonsRoomsEnv, env, parallel_env, raw_env

__all__ = ["ButtonsRoomsEnv", "env", "parallel_env", "raw_env"]

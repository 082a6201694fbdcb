"""Gymnasium environments of rad_envs (single envs and native vector envs)."""

from rad_envs.envs.buttons_rooms import ButtonsRooms as ButtonsRooms
from rad_envs.envs.token import TokenEnv as TokenEnv

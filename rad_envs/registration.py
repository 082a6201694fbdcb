"""Registers the rad_envs environments with Gymnasium (called when rad_envs is imported)."""

from __future__ import annotations


def register_envs() -> None:
    """Registers every rad_envs id with Gymnasium; idempotent."""
    import gymnasium as gym  # noqa: F401  (used by the registrations below)

    # As with Gymnasium's own envs, the time limit is the registry's: gym.make wraps the env in a
    # TimeLimit of ``max_episode_steps`` (its own argument), and gym.make_vec passes it to the
    # native vector env.
    if "RadLetter-v0" not in gym.registry:
        gym.register(
            "RadLetter-v0",
            entry_point="rad_envs.envs.letter:LetterEnv",
            vector_entry_point="rad_envs.envs.letter_vector:LetterVectorEnv",
            max_episode_steps=75,
        )
    if "RadBisim-v0" not in gym.registry:
        gym.register(
            id="RadBisim-v0",
            entry_point="rad_envs.envs.bisim:BisimEnv",
            vector_entry_point="rad_envs.envs.bisim:BisimVectorEnv",
            max_episode_steps=100,
        )
    if "RadToken-v0" not in gym.registry:
        gym.register(
            id="RadToken-v0",
            entry_point="rad_envs.envs.token:TokenEnv",
            vector_entry_point="rad_envs.envs.token:TokenVectorEnv",
            max_episode_steps=100,
        )


#: PettingZoo ids of buttons-and-rooms: (id, layout).
PETTINGZOO_BUTTONS_ROOMS = (
    ("rad/ButtonsRooms-v0", "2buttons_2agents"),
    ("rad/Buttons2-v0", "2buttons_2agents"),
    ("rad/Rooms2-v0", "2rooms_2agents"),
    ("rad/Buttons4-v0", "4buttons_4agents"),
    ("rad/Rooms4-v0", "4rooms_4agents"),
)


def register_pettingzoo_envs() -> None:
    """Registers the PettingZoo ids (called by ``import rad_envs.pettingzoo``); idempotent."""
    import pettingzoo

    module = "rad_envs.pettingzoo.buttons_rooms_v0"
    for env_id, layout in PETTINGZOO_BUTTONS_ROOMS:
        for kind, entry, registry in (
            ("parallel", "parallel_env", pettingzoo.parallel_registry),
            ("aec", "env", pettingzoo.aec_registry),
        ):
            if env_id not in registry:
                # No max_cycles: the env's own time limit (max_episode_steps, 100) applies, and
                # make(..., max_cycles=n) still passes PettingZoo's name for it.
                pettingzoo.register(
                    kind, env_id, entry_point=f"{module}:{entry}", kwargs={"layout": layout}
                )

"""The embedding transforms with no arguments on every registered env, and the shipped files."""

import hashlib
from importlib import resources

import gymnasium
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs import GymWrapper, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers the ids)
from rad_envs.registration import PETTINGZOO_BUTTONS_ROOMS  # noqa: E402
from rad_envs.torchrl import ButtonsRoomsEnv  # noqa: E402
from rad_envs.torchrl.bisim import BisimTorchEnv  # noqa: E402
from rad_envs.torchrl.embedding import (  # noqa: E402
    RadEmbedding,
    RadEmbeddingVectorWrapper,
    RadEmbeddingWrapper,
)
from rad_envs.torchrl.encoder import DEFAULT_FOR_TOKENS, SHIPPED, RadEncoder  # noqa: E402
from rad_envs.torchrl.letter import LetterTorchEnv  # noqa: E402

GYM_IDS = sorted(
    i
    for i, spec in gymnasium.registry.items()
    if isinstance(spec.entry_point, str) and spec.entry_point.startswith("rad_envs")
)
LAYOUTS = sorted({layout for _, layout in PETTINGZOO_BUTTONS_ROOMS})
#: The native torchrl face of each registered id (RadToken-v0 has none: torchrl's GymWrapper).
TORCHRL_FACES = {
    "RadLetter-v0": lambda: LetterTorchEnv(3),
    "RadBisim-v0": lambda: BisimTorchEnv(3, seed=0),
    "RadToken-v0": lambda: GymWrapper(gymnasium.make("RadToken-v0")),
}


def _alphabet(space):
    tasks = [s for s in space.spaces.values() if isinstance(s, gymnasium.spaces.Dict)]
    return tasks[0]["transitions"].shape[-1]


def test_every_registered_id_is_covered():
    assert GYM_IDS == sorted(TORCHRL_FACES)


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_default_wrapper_on_the_registered_env(env_id):
    base = gymnasium.make(env_id)
    env = RadEmbeddingWrapper(base)
    assert env.cache.encoder.name == DEFAULT_FOR_TOKENS[_alphabet(base.observation_space)]
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            obs, _ = env.reset()


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_default_vector_wrapper_on_the_registered_env(env_id):
    env = RadEmbeddingVectorWrapper(gymnasium.make_vec(env_id, num_envs=3))
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id", GYM_IDS)
def test_default_transform_on_the_torchrl_face(env_id):
    env = TransformedEnv(TORCHRL_FACES[env_id](), RadEmbedding())
    check_env_specs(env, seed=0)
    td = env.rollout(4, break_when_any_done=False)
    for key in env.transform.out_keys:
        assert td[key].shape[-1] == 32 and td[key].dtype == torch.float32


@pytest.mark.parametrize("layout", LAYOUTS)
def test_default_transform_on_buttons_and_rooms(layout):
    env = TransformedEnv(ButtonsRoomsEnv(2, layout), RadEmbedding())
    check_env_specs(env, seed=0)
    assert env.transform.in_keys == [("agents", "task")]


def test_no_fitting_encoder_names_the_alphabet_and_the_command():
    with pytest.raises(ValueError, match="reads 7 tokens") as e:
        RadEmbeddingWrapper(gymnasium.make("RadLetter-v0", n_letters=7))
    msg = str(e.value)
    sizes = ", ".join(str(k) for k in sorted(DEFAULT_FOR_TOKENS))
    assert f"the shipped ones read {sizes}" in msg and "rad-envs pretrain --n-tokens 7" in msg
    with pytest.raises(ValueError, match="reads 7 tokens"):
        TransformedEnv(LetterTorchEnv(2, n_letters=7), RadEmbedding()).reset()
    with pytest.raises(ValueError, match="name: expected one of"):
        RadEncoder.pretrained("no-such-encoder")


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_files_match_their_docstring(name):
    ref = resources.files("rad_envs") / "data" / f"{SHIPPED[name]}.safetensors"
    digest = hashlib.sha256(ref.read_bytes()).hexdigest()
    doc = " ".join(RadEncoder.pretrained.__doc__.split())
    enc = RadEncoder.pretrained(name)
    # the docstring's table row: name, sha256 prefix, alphabet, the exact command
    assert f"``{name}``" in doc and digest[:16] in doc, (name, digest)
    assert f"{enc.n_tokens} tokens" in doc.split(f"``{name}``", 1)[1].split("``rad-", 1)[0]
    assert " ".join(enc.metadata["trained_by"].split()) in doc
    assert enc.config.encoder_dim == 32 and enc.config.n_heads == 4

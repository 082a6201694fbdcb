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
from rad_envs.embedding import Encoder, RadEmbeddingVectorWrapper, RadEmbeddingWrapper  # noqa: E402
from rad_envs.registration import PETTINGZOO_BUTTONS_ROOMS  # noqa: E402
from rad_envs.torchrl import ButtonsRoomsTorchEnv  # noqa: E402
from rad_envs.torchrl.bisim import BisimTorchEnv  # noqa: E402
from rad_envs.torchrl.embedding import RadEmbedding  # noqa: E402
from rad_envs.torchrl.encoder import DEFAULT, SHIPPED, RadEncoder  # noqa: E402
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
    assert env.cache.encoder.name == DEFAULT
    assert env.cache.encoder.n_tokens == _alphabet(base.observation_space)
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
    env = TransformedEnv(ButtonsRoomsTorchEnv(2, layout), RadEmbedding())
    check_env_specs(env, seed=0)
    assert env.transform.in_keys == [("agents", "task")]


def test_no_fitting_encoder_names_the_alphabet_and_the_command():
    from rad_envs import RADSampler

    big = RADSampler(n_tokens=14)
    with pytest.raises(ValueError, match="reads 14 tokens") as e:
        RadEmbeddingWrapper(gymnasium.make("RadBisim-v0", sampler=big))
    msg = str(e.value)
    assert "serve alphabets of 1 to 12 tokens" in msg
    assert "rad-envs pretrain --n-tokens 14" in msg
    with pytest.raises(ValueError, match="reads 14 tokens"):
        TransformedEnv(BisimTorchEnv(2, sampler=big), RadEmbedding()).reset()
    with pytest.raises(ValueError, match="name: expected one of"):
        RadEncoder.pretrained("no-such-encoder")
    with pytest.raises(ValueError, match="reads 12 tokens"):
        RadEncoder.pretrained("rad-paper", n_tokens=12)
    with pytest.raises(ValueError, match="reads 12 tokens"):
        Encoder.pretrained("rad-paper", n_tokens=12)
    with pytest.raises(ValueError, match="name: expected one of"):
        Encoder.pretrained("no-such-encoder")


def test_restricted_encoder_drops_the_missing_tokens():
    from rad_envs import RADSampler

    enc = RadEncoder.pretrained(n_tokens=12)
    small = enc.restricted(10)
    assert small.n_tokens == 10 and small.policy_head.weight.shape == (10, 32)
    w, ws = enc.linear_e.weight, small.linear_e.weight  # columns [h_src(4), tokens, h_tgt(4)]
    assert torch.equal(ws[:, :14], w[:, :14]) and torch.equal(ws[:, 14:], w[:, 16:])
    assert torch.equal(small.policy_head.weight, enc.policy_head.weight[:10])
    assert torch.equal(small.gatv2.W_a.weight, enc.gatv2.W_a.weight)
    assert torch.equal(enc.restricted(12).linear_e.weight, w)
    # the default for 10 tokens is exactly this restriction, and it stays exact
    batch = RADSampler(n_tokens=10).sample_batch(64, seed=3)
    with torch.no_grad():
        assert torch.equal(RadEncoder.pretrained()(batch), small(batch))
    with pytest.raises(ValueError, match="n_tokens: the encoder reads 12 tokens"):
        enc.restricted(13)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_files_match_their_docstring(name):
    ref = resources.files("rad_envs") / "data" / f"{SHIPPED[name]}.safetensors"
    digest = hashlib.sha256(ref.read_bytes()).hexdigest()
    doc = " ".join(RadEncoder.pretrained.__doc__.split())
    with resources.as_file(ref) as path:
        enc = RadEncoder.load(path)  # at its own alphabet (pretrained() restricts to 10)
    # the docstring's table row: name, sha256 prefix, alphabet, the exact command
    assert f"``{name}``" in doc and digest[:16] in doc, (name, digest)
    assert f"{enc.n_tokens} tokens" in doc.split(f"``{name}``", 1)[1].split("``rad-", 1)[0]
    assert " ".join(enc.metadata["trained_by"].split()) in doc
    assert enc.config.encoder_dim == 32 and enc.config.n_heads == 4

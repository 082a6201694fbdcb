"""Conjunction observations through every embedding face, against ``Encoder.embed_batch``.

The reference path is independent of the faces: the env's own tasks (``env.unwrapped.task``,
the engines' ``task(i)``) as a ``CDFABatch.from_cdfas`` batch, embedded by the encoder.
"""

import gymnasium
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from torchrl.envs import GymWrapper, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import rad_envs  # noqa: E402, F401  (registers the ids)
from rad_envs import (  # noqa: E402
    CDFA,
    CDFABatch,
    CompositionalRADSampler,
    CompositionalReachSampler,
    RADSampler,
)
from rad_envs.embedding import (  # noqa: E402
    EmbeddingCache,
    Encoder,
    RadEmbeddingVectorWrapper,
    RadEmbeddingWrapper,
    TaskEmbedding,
)
from rad_envs.envs.letter import LetterEnv  # noqa: E402
from rad_envs.pettingzoo import buttons_rooms_v0  # noqa: E402
from rad_envs.pettingzoo.embedding import RadEmbeddingParallelWrapper  # noqa: E402
from rad_envs.torchrl.bisim import BisimTorchEnv  # noqa: E402
from rad_envs.torchrl.buttons_rooms import ButtonsRoomsTorchEnv  # noqa: E402
from rad_envs.torchrl.embedding import RadEmbedding  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.torchrl.letter import LetterTorchEnv  # noqa: E402


@pytest.fixture(scope="module")
def torch_encoder():
    """The shipped encoder over 12 tokens with an AND node (seeded)."""
    return RadEncoder.pretrained(n_tokens=12).with_and_node(torch.Generator().manual_seed(0))


@pytest.fixture(scope="module")
def encoder(torch_encoder):
    return Encoder(torch_encoder.config, torch_encoder.state_dict())


def reference(encoder, cdfas, n_tokens):
    """``encoder``'s embeddings of ``cdfas`` (a DFA in it as the conjunction of one)."""
    enc = encoder if encoder.n_tokens == n_tokens else encoder.restricted(n_tokens)
    cdfas = [c if isinstance(c, CDFA) else CDFA([c]) for c in cdfas]
    return enc.embed_batch(CDFABatch.from_cdfas(cdfas))


def obs_of(batch, lead=None):
    arrays = {
        "transitions": batch.transitions,
        "accepting": batch.accepting,
        "n_states": batch.n_states,
        "n_conjuncts": batch.n_conjuncts,
    }
    if lead is not None:
        arrays = {k: v.reshape(*lead, *v.shape[1:]) for k, v in arrays.items()}
    return arrays


def test_cache_embeds_conjunctions_bitwise_and_counts_hits(encoder):
    batch = CompositionalRADSampler(n_tokens=12).sample_batch(6, seed=0)
    want = encoder.embed_batch(batch)
    cache = EmbeddingCache(encoder)
    z = cache(obs_of(batch, (2, 3)))
    assert z.shape == (2, 3, 32) and z.dtype == np.float32
    assert np.array_equal(z.reshape(6, 32), want)
    again = cache(batch)
    assert np.array_equal(again, want) and cache.hit_rate == 0.5
    tensors = {k: torch.from_numpy(v) for k, v in obs_of(batch).items()}
    assert np.array_equal(cache(tensors), want)
    cdfas = [batch.get(i) for i in range(len(batch))]
    assert np.array_equal(want, reference(encoder, cdfas, 12))
    # DFA rows and conjunction rows never share a key, even for a conjunction of one.
    dfas = RADSampler(n_tokens=12).sample_batch(3, seed=1)
    cache(dfas)
    one = CDFABatch.from_cdfas([CDFA([d]) for d in dfas])
    assert np.array_equal(cache(one), encoder.embed_batch(one))
    with pytest.raises(ValueError, match="tokens"):
        cache(CompositionalRADSampler(n_tokens=10).sample_batch(2, seed=0))
    bad = {**obs_of(batch), "n_conjuncts": batch.n_conjuncts + 9}
    with pytest.raises(ValueError, match="n_conjuncts"):
        cache(bad)


def test_cache_without_and_node(encoder):
    """Conjunctions of at most one conjunct embed as that DFA; more raise ValueError."""
    plain = Encoder.pretrained(n_tokens=12)
    cache = EmbeddingCache(plain)
    dfas = RADSampler(n_tokens=12).sample_batch(4, seed=2)
    ones = CDFABatch.from_cdfas([CDFA([d]) for d in dfas])
    assert np.array_equal(cache(obs_of(ones)), plain.embed_batch(dfas))
    assert not cache.and_node and EmbeddingCache(encoder).and_node
    many = CompositionalRADSampler(n_tokens=12, min_conjuncts=2).sample_batch(2, seed=0)
    with pytest.raises(ValueError, match="AND node"):
        cache(many)


def own_first(n_agents, i):
    """The agents whose tasks agent ``i`` observes, in order (docs/buttons_rooms.md)."""
    return [i, *(j for j in range(n_agents) if j != i)]


# check_env warns that it is given a wrapped env; checking the wrapper is the point here
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_gymnasium_wrapper_on_conjunction_tasks(encoder):
    sampler = CompositionalRADSampler(n_tokens=12)
    env = RadEmbeddingWrapper(LetterEnv(sampler=sampler), encoder)
    check_env(env, skip_render_check=True)
    assert env.observation_space["task"].shape == (32,)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        assert np.array_equal(obs["task"], reference(encoder, [env.unwrapped.task], 12)[0])
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()


def test_construction_refuses_conjunctions_without_and_node():
    plain = Encoder.pretrained(n_tokens=12)
    base = gymnasium.make("RadLetter-v0", sampler=CompositionalRADSampler(n_tokens=12))
    with pytest.raises(ValueError, match="task: conjunctions of up to 5 conjuncts.*AND node"):
        RadEmbeddingWrapper(base, plain)
    with pytest.raises(ValueError, match="AND node"):
        letter = LetterTorchEnv(2, sampler=CompositionalRADSampler(n_tokens=12))
        TransformedEnv(letter, RadEmbedding(encoder=plain))
    # One conjunct at most: the plain encoder embeds it as the DFA.
    single = CompositionalRADSampler(n_tokens=12, max_conjuncts=1)
    env = RadEmbeddingWrapper(gymnasium.make("RadLetter-v0", sampler=single), plain)
    obs, _ = env.reset(seed=3)
    assert np.array_equal(obs["task"], plain.embed([env.unwrapped.task.conjuncts[0]])[0])


def test_vector_wrapper_on_conjunction_tasks(encoder):
    sampler = CompositionalRADSampler(n_tokens=12)
    base = gymnasium.make_vec("RadLetter-v0", num_envs=3, sampler=sampler)
    env = RadEmbeddingVectorWrapper(base, encoder)
    assert env.single_observation_space["task"].shape == (32,)
    obs, _ = env.reset(seed=0)
    for _ in range(6):
        assert env.observation_space.contains(obs)
        tasks = [base.unwrapped.engine.task(i) for i in range(3)]
        assert np.array_equal(obs["task"], reference(encoder, tasks, 12))
        obs, *_ = env.step(env.action_space.sample())


def test_pettingzoo_wrapper_on_team_conjunctions(encoder):
    sampler = CompositionalReachSampler(n_tokens=10, max_conjuncts=3)
    base = buttons_rooms_v0.parallel_env(sampler=sampler)
    env = RadEmbeddingParallelWrapper(base, encoder.restricted(10))
    obs, _ = env.reset(seed=0)
    for agent, o in obs.items():
        assert env.observation_space(agent).contains(o)
        i, engine = base.possible_agents.index(agent), base.unwrapped.engine
        tasks = [engine.task(0, j) for j in own_first(engine.n_agents, i)]
        assert np.array_equal(o["task"], reference(encoder, tasks, 10))
    with pytest.raises(ValueError, match="AND node"):
        RadEmbeddingParallelWrapper(
            buttons_rooms_v0.parallel_env(sampler=sampler), Encoder.pretrained(n_tokens=10)
        )


def test_task_embedding_on_a_conjunction_space(encoder):
    space = gymnasium.make(
        "RadLetter-v0", sampler=CompositionalRADSampler(n_tokens=12)
    ).observation_space["task"]
    emb = TaskEmbedding(space, encoder)
    assert emb.keys is None and emb.observation_space.shape == (32,)
    batch = CompositionalRADSampler(n_tokens=12).sample_batch(2, seed=4)
    assert np.array_equal(emb(obs_of(batch)), encoder.embed_batch(batch))


TORCH_ENVS = {
    "letter": (lambda: LetterTorchEnv(3, sampler=CompositionalRADSampler(n_tokens=12)), 12),
    "buttons": (
        lambda: ButtonsRoomsTorchEnv(2, sampler=CompositionalReachSampler(n_tokens=10)),
        10,
    ),
    "bisim": (lambda: BisimTorchEnv(2, sampler=CompositionalRADSampler(n_tokens=10), seed=0), 10),
    "gym-token": (
        lambda: GymWrapper(
            gymnasium.make("RadToken-v0", sampler=CompositionalRADSampler(n_tokens=10))
        ),
        10,
    ),
}


def _engine_tasks(base, name):
    """The current tasks of a torchrl env's engine, by env (and agent, or side)."""
    if name == "letter":
        return [base.engine.task(i) for i in range(3)], (3,)
    if name == "buttons":
        e, A = base._engine, base._engine.n_agents
        tasks = [e.task(i, j) for i in range(2) for a in range(A) for j in own_first(A, a)]
        return tasks, (2, A, A)
    return None, None


@pytest.mark.parametrize("name", sorted(TORCH_ENVS))
def test_torchrl_envs_with_compositional_samplers(name, torch_encoder):
    make, k = TORCH_ENVS[name]
    base = make()
    base.set_seed(0)
    check_env_specs(base)
    enc = torch_encoder if k == 12 else torch_encoder.restricted(k)
    env = TransformedEnv(make(), RadEmbedding(encoder=enc))
    env.set_seed(1)
    check_env_specs(env)
    td = env.reset()
    for _ in range(4):
        tasks, lead = _engine_tasks(env.base_env, name)
        if tasks is not None:
            key = "task" if name == "letter" else ("agents", "task")
            want = reference(Encoder(enc.config, enc.state_dict()), tasks, k)
            assert np.array_equal(td[key].numpy(), want.reshape(*lead, -1))
        td = env.rand_step(td)["next"]
        if td["done"].any():
            td = env.reset()

"""LetterWorld PPO collection with torchrl's ``DistributedCollector``, on this machine.

Two collector nodes are spawned locally (``launcher="mp"``, gloo over localhost), each stepping
half of the run's envs, as ``make_collector``'s worker processes do. Batches are stacks of one
sub-batch per node, and the nodes act with the trainer's weights as of the last
``update_policy_weights_()``. benchmarks/README.md has the multi-machine recipe.
"""

from __future__ import annotations

import copy
import dataclasses
import multiprocessing
import socket
import time

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from rad_envs.torchrl.letter import LetterTorchEnv  # noqa: E402
from rad_envs.train.letter import (  # noqa: E402
    LetterPPOConfig,
    make_agent,
    make_distributed_collector,
    make_env,
)


def _free_port_block(n: int = 3) -> int:
    """A port ``p`` with ``p .. p + n - 1`` free: the collector binds ``p`` (rendezvous), ``p + 1``
    (its store) and ``p + 2`` (the weight-sync store); only the first has no retry."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p + n > 65535:
            continue
        socks = []
        try:
            for q in range(p, p + n):
                socks.append(socket.socket())
                socks[-1].bind(("127.0.0.1", q))
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of free ports")


def _favour(actor, action: int) -> None:
    """Sets the actor's last layer so that its logits are ``30`` for ``action``, ``0`` else."""
    last = actor.module[0][1].module[-1]  # ProbabilisticActor > Sequential(trunk, head) > MLP
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        last.bias[action] = 30.0


@pytest.mark.timeout(150)  # a lost node blocks the rendezvous: fail instead of hanging
def test_distributed_collector_letterworld_two_local_nodes(monkeypatch):
    # The collector writes MASTER_ADDR / MASTER_PORT into os.environ: monkeypatch restores them.
    # Children inherit the environment: one thread each (the machine has two cores).
    port = _free_port_block()
    monkeypatch.setenv("MASTER_ADDR", "localhost")
    monkeypatch.setenv("MASTER_PORT", str(port))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    start = time.perf_counter()
    config = LetterPPOConfig(encoder="frozen", num_envs=4, steps_per_env=8, seed=3)
    config = dataclasses.replace(config, total_frames=4 * config.frames_per_batch)
    nodes, per, steps = 2, config.num_envs // 2, config.steps_per_env
    probe = LetterTorchEnv(1, n_letters=config.n_letters, grid_size=config.grid_size)
    channels = probe.observation_spec["grid"].shape[-3]
    probe.close()
    trainer = make_agent(config, channels)
    # On launcher="mp" the workers receive the actor through multiprocessing, which moves its
    # parameters to shared memory: the nodes would follow every in-place change of the
    # collector's actor without any update call. The collector gets a copy, and the weights
    # are sent from ``trainer.actor``: only update_policy_weights_ can carry them, as across
    # machines.
    handed = dataclasses.replace(trainer, actor=copy.deepcopy(trainer.actor))
    before = set(multiprocessing.active_children())
    collector = None
    try:
        collector = make_distributed_collector(config, handed, nodes, tcp_port=port)
        batches = []
        for i, data in enumerate(collector):
            batches.append(data.clone())
            if i == 0:
                _favour(trainer.actor, 3)
                collector.update_policy_weights_(trainer.actor)
            elif i == 1:
                _favour(trainer.actor, 1)  # not sent
            elif i == 2:
                collector.update_policy_weights_(trainer.actor)
    finally:
        if collector is not None:
            collector.shutdown()
        for child in set(multiprocessing.active_children()) - before:
            child.terminate()
            child.join(10)
    seconds = time.perf_counter() - start

    assert len(batches) == 4
    for data in batches:
        assert data.batch_size == (nodes, per, steps)
        assert data.numel() == config.frames_per_batch
        for key in ("grid", "task_embedding", "action", "action_log_prob", "logits"):
            assert key in data.keys()
        g = config.grid_size
        assert data["grid"].shape == (nodes, per, steps, channels, g, g)
        assert data["task_embedding"].shape == (nodes, per, steps, 32)
        assert data["next", "reward"].shape == (nodes, per, steps, 1)
        assert ("collector", "traj_ids") in data.keys(include_nested=True)
        # what train() does with a batch: flatten the node and env dimensions
        flat = data.reshape(-1, steps)
        assert flat.batch_size == (nodes * per, steps)
        assert torch.equal(flat["action"][per:], data["action"][1])

    # Node w steps envs w*per.. of the run: together, exactly the first observations of one
    # batch of all num_envs envs on the seed's map, so the nodes share the map and draw the tasks
    # of different streams.
    ref = make_env(config, config.num_envs).reset()
    first = batches[0][:, :, 0]
    assert torch.equal(first["grid"].reshape(-1, *first["grid"].shape[2:]), ref["grid"])
    torch.testing.assert_close(first["task_embedding"].reshape(-1, 32), ref["task_embedding"])
    assert not torch.allclose(first["task_embedding"][0], first["task_embedding"][1])
    other = make_env(dataclasses.replace(config, seed=config.seed + 1), per).reset()
    assert not torch.equal(first["grid"][0], other["grid"])  # the check sees the map

    # Weights: the initial ones (sampled actions vary), then the sent ones, then no change
    # without an update, then the sent ones again.
    assert batches[0]["action"].unique().numel() > 1
    assert not torch.equal(batches[0]["logits"][..., 0], batches[0]["logits"][..., 1])
    for data, action in zip(batches[1:], (3, 3, 1), strict=True):
        want = torch.zeros(4)
        want[action] = 30.0
        assert (data["action"] == action).all(), data["action"]
        assert torch.equal(data["logits"], want.expand_as(data["logits"]))
    print(f"distributed collection test: {seconds:.1f} s")

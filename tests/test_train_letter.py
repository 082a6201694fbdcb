import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from _scripts import ROOT, load_script  # noqa: E402
from test_smoke import HIDE  # noqa: E402

from rad_envs import CDFABatch  # noqa: E402
from rad_envs.torchrl.encoder import RadEncoder  # noqa: E402
from rad_envs.train import letter  # noqa: E402

# One-letter tasks ("eventually x"): a random walk already succeeds most of the time, so what
# PPO must learn within a few thousand frames is to get there faster.
REACH = letter.LetterPPOConfig(
    sampler="reach",
    min_size=2,
    max_size=2,
    total_frames=12288,
    eval_every=4096,
    eval_episodes=128,
    lr=1e-3,
    seed=0,
)
TINY = replace(REACH, total_frames=2048, eval_every=2048, eval_episodes=16, ood_episodes=16)


@pytest.fixture(scope="module")
def reach_run():
    return letter.train(REACH, ood=False)


def test_training_beats_the_untrained_policy(reach_run):
    evals = [r for r in reach_run.curve if "success_rate" in r]
    assert [r["frames"] for r in evals] == [0, 4096, 8192, 12288]
    first, last = evals[0], evals[-1]
    assert last["discounted_return"] > first["discounted_return"] + 0.15, (first, last)
    assert last["episode_length"] < 0.7 * first["episode_length"], (first, last)
    assert last["success_rate"] >= first["success_rate"]
    assert reach_run.curve[-1]["cache_hit_rate"] > 0.9  # few distinct tasks: the cache serves


def test_same_seed_same_run(reach_run):
    again = letter.train(replace(REACH, total_frames=4096), ood=False)
    keys = ("frames", "success_rate", "discounted_return", "loss_objective", "loss_critic")
    for a, b in zip(again.curve, reach_run.curve[: len(again.curve)], strict=True):
        assert {k: a.get(k) for k in keys} == {k: b.get(k) for k in keys}


@pytest.mark.parametrize("mode", ["scratch", "finetune"])
def test_end_to_end_modes_train_the_encoder(mode):
    config = replace(TINY, encoder=mode)
    torch.manual_seed(config.seed)
    result = letter.train(config, ood=False)
    enc = result.agent.trunk.encoder
    shipped = RadEncoder.pretrained(n_tokens=config.n_letters)
    moved = [
        float((p - q).detach().abs().max())
        for p, q in zip(enc.encoder_parameters(), shipped.encoder_parameters(), strict=True)
    ]
    assert all(m > 0 for m in moved)
    if mode == "finetune":
        assert max(moved) < 0.1  # one update of lr 1e-3 from the shipped weights
    # the frozen encoder of the frozen mode is not in the optimiser
    frozen = letter.make_agent(replace(config, encoder="frozen"), 11)
    assert frozen.trunk.encoder is None
    assert len(frozen.params) + len(enc.encoder_parameters()) == len(result.agent.params)


def test_fingerprint_follows_weight_changes():
    enc = RadEncoder()
    before = enc.fingerprint()
    with torch.no_grad():
        enc.g_embed.weight.data.add_(1e-3)
    assert enc.fingerprint() != before


def test_save_and_load_agent(tmp_path):
    result = letter.train(TINY, ood=False)
    path = tmp_path / "policy.safetensors"
    letter.save_agent(result.agent, TINY, path)
    agent, config = letter.load_agent(path)
    assert config == TINY
    env = letter.make_env(TINY, 8)
    td = env.reset()
    a = result.agent.actor(td.clone())["logits"]
    b = agent.actor(td.clone())["logits"]
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    # raw observations, as rad_envs.rerun.record hands them over, work through the wrapper
    raw = letter.LetterTorchEnv(8, sampler=TINY.make_sampler())
    out = letter.observation_policy(agent)(raw.reset())
    assert out["action"].shape == (8,)


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="encoder"):
        letter.LetterPPOConfig(encoder="gru").validate()
    with pytest.raises(ValueError, match="minibatch_size"):
        letter.LetterPPOConfig(minibatch_size=300).validate()
    with pytest.raises(ValueError, match="collectors"):
        letter.LetterPPOConfig(collectors=3).validate()
    with pytest.raises(ValueError, match="sampler"):
        letter.LetterPPOConfig(sampler="ltl").validate()


def test_multiprocess_collectors_train():
    config = replace(TINY, total_frames=4096, collectors=2)
    result = letter.train(config, ood=False)
    assert result.curve[-1]["frames"] == 4096
    assert result.curve[-1]["train_episodes"] > 0


def test_benchmark_script_writes_its_outputs(tmp_path):
    bench = load_script("ppo_letter")
    common = ["--frames", "2048", "--eval-every", "2048", "--eval-episodes", "16"]
    common += ["--ood-episodes", "16", "--jobs", "1"]
    args = [*common, "--seeds", "0", "--conditions", "frozen"]
    assert bench.main([*args, "--output", str(tmp_path)]) == 0
    for name in ("frozen_seed0.csv", "frozen_seed0.json", "learning_curves.png", "results.md"):
        assert (tmp_path / name).stat().st_size > 0, name
    meta = json.loads((tmp_path / "frozen_seed0.json").read_text())
    config = letter.LetterPPOConfig(**meta["config"])
    assert meta["frames"] == 2048 and set(meta["ood"]) == set(letter.ood_families(config))
    assert not any(f.startswith("compositional_") for f in meta["ood"])
    assert "| frozen RAD encoder |" in (tmp_path / "results.md").read_text()
    # run again: the finished run is read back, not trained again
    before = (tmp_path / "frozen_seed0.csv").stat().st_mtime_ns
    assert bench.main([*args, "--output", str(tmp_path)]) == 0
    assert (tmp_path / "frozen_seed0.csv").stat().st_mtime_ns == before
    # --report-only trains nothing and reports each condition over the seeds it has finished
    (tmp_path / "results.md").unlink()
    grid = ["--conditions", "frozen", "scratch", "--seeds", "0", "1", "--report-only"]
    assert bench.main([*common, *grid, "--output", str(tmp_path)]) == 0
    table = (tmp_path / "results.md").read_text()
    assert "| frozen RAD encoder | 0 |" in table and "encoder end to end" not in table
    assert not (tmp_path / "scratch_seed0.csv").exists()
    with pytest.raises(FileNotFoundError, match="no finished run"):
        bench.main([*common, *grid, "--output", str(tmp_path / "empty")])


def test_no_task_mode_ignores_the_task():
    config = replace(
        TINY, encoder="no_task", sampler="compositional_rad", min_size=None, max_size=4
    )
    config.validate()  # no encoder needed: no AND node asked for
    env = letter.make_env(config, 8)
    td = env.reset()
    agent = letter.make_agent(config, td["grid"].shape[-3])
    assert agent.trunk.encoder is None and agent.trunk.out_dim == agent.trunk.cnn.out_dim
    other = letter.make_env(replace(config, seed=1), 8).reset()
    td2 = td.clone()
    td2["task"] = other["task"]  # the same grids with other tasks
    a = agent.actor(td.clone())["logits"]
    b = agent.actor(td2)["logits"]
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    result = letter.train(replace(config, ood_episodes=4))
    assert result.curve[-1]["frames"] == 2048
    assert list(result.ood) == [
        *[f for f in letter.ood_families(config) if f != config.sampler],
        config.sampler,
    ]
    assert "compositional_parity" in result.ood and "rad" in result.ood


def test_conjunction_tasks_need_an_and_node_encoder(tmp_path):
    config = replace(TINY, sampler="compositional_rad", min_size=None, max_size=4)
    assert config.conjunctions and not TINY.conjunctions
    for mode in ("frozen", "finetune"):
        with pytest.raises(ValueError, match="pretrained: .*no AND node"):
            replace(config, encoder=mode).validate()
    replace(config, encoder="scratch").validate()  # the scratch encoder gets an AND node
    assert letter.make_agent(replace(config, encoder="scratch"), 11).trunk.encoder.and_node
    with pytest.raises(ValueError, match="pretrained: expected one of"):
        replace(TINY, pretrained=str(tmp_path / "missing.safetensors")).validate()
    # an encoder file with an AND node passes, and is the one the run embeds with
    enc = RadEncoder.pretrained(n_tokens=12).with_and_node(torch.Generator().manual_seed(0))
    enc.save(tmp_path / "and.safetensors")
    replace(config, pretrained=str(tmp_path / "and.safetensors")).validate()
    ft = letter.make_agent(
        replace(config, encoder="finetune", pretrained=str(tmp_path / "and.safetensors")), 11
    )
    for p, q in zip(ft.trunk.encoder.state_dict().values(), enc.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_demo_writes_curve_weights_and_recording(tmp_path, capsys):
    pytest.importorskip("rerun")
    from rad_envs.cli import main

    args = ["demo", "--frames", "2048", "--eval-every", "2048", "--eval-episodes", "16"]
    args += ["--ood-episodes", "16", "--episodes", "2", "--no-progress"]
    assert main([*args, "--output", str(tmp_path)]) == 0
    for name in ("learning_curve.png", "policy.safetensors", "episodes.rrd", "config.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    # the run log: torchrl's CSV logger, one step,value file per metric
    rows = (tmp_path / "logs" / "demo" / "scalars" / "success_rate.csv").read_text().split()
    assert [int(r.split(",")[0]) for r in rows] == [0, 2048]
    out = capsys.readouterr().out
    assert f"rerun {tmp_path / 'episodes.rrd'}" in out
    agent, config = letter.load_agent(tmp_path / "policy.safetensors")
    assert config.encoder == "frozen" and config.total_frames == 2048
    # the saved agent drives a recording
    rrd = tmp_path / "agent.rrd"
    args = ["record", "--agent", str(tmp_path / "policy.safetensors"), "--episodes", "2"]
    assert main([*args, "--out", str(rrd)]) == 0
    assert rrd.stat().st_size > 0
    assert "episode 1:" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([*args, "--out", str(rrd), "--policy", "x:y"])


def test_defaults_are_the_envs(tmp_path):
    import gymnasium as gym

    import rad_envs  # noqa: F401 - registers the ids

    config = letter.LetterPPOConfig()
    env = gym.make("RadLetter-v0")
    engine = env.unwrapped.engine
    assert config.n_letters == engine.n_letters == 12
    assert config.grid_size == engine.grid_size
    assert config.max_episode_steps == env.spec.max_episode_steps
    # a policy trained with the defaults acts in the default env, from its file alone
    result = letter.train(replace(TINY, n_letters=config.n_letters), ood=False)
    path = tmp_path / "policy.safetensors"
    letter.save_agent(result.agent, result.config, path)
    agent, saved = letter.load_agent(path)
    obs, _ = env.reset(seed=0)
    td = letter.make_env(saved, 1).reset()
    policy = letter.observation_policy(agent, config=saved)
    raw = {"grid": torch.from_numpy(obs["grid"])[None]}
    raw["task"] = {k: torch.as_tensor(v)[None] for k, v in obs["task"].items()}
    from tensordict import TensorDict

    out = policy(TensorDict(raw, batch_size=[1]))
    assert out["action"].shape == (1,) and td["grid"].shape[1:] == raw["grid"].shape[1:]


# What a trainer's user without a package of the torchrl extra runs, one line each; the message
# must name the extra. In one interpreter (torch is imported once): the packages are hidden as
# in test_smoke, matplotlib's cases with scipy hidden too, scipy's alone (matplotlib imported).
MISSING = {
    "safetensors": [
        "from rad_envs.train import letter; letter.save_agent(None, None, 'a.safetensors')",
        "from rad_envs.train import letter; letter.load_agent('a.safetensors')",
        "from rad_envs.train import buttons_rooms as b; b.save_agent(None, None, 'a.safetensors')",
        "from rad_envs.train import buttons_rooms as b; b.load_agent('a.safetensors')",
        "from rad_envs.cli import main; main(['record', '--agent', 'a', '--out', 'a.rrd'])",
    ],
    "matplotlib": [
        "from rad_envs.train import letter; letter.plot_curves({}, 'a.png')",
        "from rad_envs.train import buttons_rooms as b; b.plot_curves({}, 'a.png', '')",
        "from rad_envs.train import pretrain; pretrain.plot_curve([], 'a.png')",
    ],
    "scipy": ["from rad_envs.train import letter; letter.plot_curves({}, 'a.png')"],
}
# Runs each case; prints its error's last line (the CLI's: what it wrote to stderr).
RUN_CASES = """
import contextlib, io, json
for hidden, code in json.loads(sys.argv[2]):
    HIDDEN.clear()
    HIDDEN.update(p for p in ("safetensors", "scipy", "matplotlib") if p == hidden or
                  hidden == "matplotlib" and p == "scipy")
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            exec(code, {})
        print("no error")
    except SystemExit:
        print(err.getvalue().strip().splitlines()[-1])
    except ImportError as e:
        print(e)
"""


def test_a_missing_package_of_the_trainers_names_its_extra(tmp_path):
    cases = [(hidden, code) for hidden, codes in MISSING.items() for code in codes]
    out = subprocess.run(
        [sys.executable, "-c", HIDE + RUN_CASES, "", json.dumps(cases)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == len(cases), out.stdout
    for (hidden, code), line in zip(cases, lines, strict=True):
        assert f"needs {hidden}: pip install 'rad_envs[torchrl]'" in line, (code, line)


@pytest.mark.parametrize("mode", ["frozen", "finetune", "scratch"])
def test_every_arm_trains_on_conjunctions(tmp_path, mode):
    enc = RadEncoder.pretrained(n_tokens=12).with_and_node(torch.Generator().manual_seed(0))
    enc.save(tmp_path / "and.safetensors")
    config = replace(
        TINY,
        encoder=mode,
        sampler="compositional_rad",
        min_size=None,
        max_size=4,
        pretrained=str(tmp_path / "and.safetensors"),
        ood_episodes=4,
    )
    result = letter.train(config)
    assert result.curve[-1]["frames"] == 2048 and result.curve[-1]["train_episodes"] > 0
    assert set(result.ood) == set(letter.ood_families(config))
    if mode == "frozen":
        # the policy acted on the run's encoder's embeddings of each env's conjunction
        env = letter.make_env(config, 4)
        td = env.reset()
        tasks = [env.base_env.engine.task(i) for i in range(4)]
        want = letter.pretrained_encoder(letter.Encoder, config).embed_batch(
            CDFABatch.from_cdfas(tasks)
        )
        np.testing.assert_array_equal(td["task_embedding"].numpy(), want)

import jax
import numpy as np
import pytest
from typer.testing import CliRunner

from gamma_coop.cli import app
from gamma_coop.overcooked import Overcooked
from gamma_coop.overcooked.render import render_rgb, render_text


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    from gamma_coop.overcooked.pettingzoo_env import OvercookedParallelEnv
    parallel_api_test(OvercookedParallelEnv("cramped_room", horizon=30), num_cycles=40)
    env = OvercookedParallelEnv("cramped_room", obs="featurized", horizon=5)
    obs, _ = env.reset(seed=3)
    assert obs["agent_0"].shape == (96,)
    for _ in range(5):
        obs, rewards, terms, truncs, infos = env.step({"agent_0": 5, "agent_1": 4})
    assert all(truncs.values()) and "shaped_reward" in infos["agent_0"]
    with pytest.raises(ValueError, match="actions must be in 0..5"):
        env.reset()
        env.step({"agent_0": 9, "agent_1": 0})


def test_render_text_and_rgb():
    env = Overcooked("cramped_room")
    state = env.reset(None)
    text = render_text(env, state)
    assert text.splitlines()[0] == "X X P X X " and "t=0" in text
    frame = render_rgb(env, state, tile=16)
    assert frame.shape == (4 * 16, 5 * 16, 3) and frame.dtype == np.uint8


def test_cli_render_gif_and_errors(tmp_path):
    runner = CliRunner()
    out = tmp_path / "e.gif"
    result = runner.invoke(app, ["render", "--layout", "coordination_ring", "--steps", "20", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 1000 and "21 frames" in result.output
    result = runner.invoke(app, ["render", "--layout", "nowhere"])
    assert result.exit_code == 2 and "unknown layout 'nowhere'" in result.output
    result = runner.invoke(app, ["render", "--steps", "0"])
    assert result.exit_code == 2
    result = runner.invoke(app, ["data", "info", str(tmp_path / "missing.npz")])
    assert result.exit_code == 2 and "no such trajectory file" in result.output
    result = runner.invoke(app, ["bench", "env", "--batches", "x"])
    assert result.exit_code == 2 and "--batches" in result.output


def test_cli_bench_env_small(tmp_path):
    import json
    import subprocess
    import sys
    out = tmp_path / "b.json"
    result = subprocess.run([sys.executable, "-m", "gamma_coop.cli", "bench", "env", "--layouts", "cramped_room",
                             "--batches", "2", "--steps", "5", "--repeats", "1", "--modes", "obs", "--json", str(out)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    assert "env steps per second" in result.stdout and "cramped_room" in result.stdout
    records = json.loads(out.read_text())
    impls = {r["impl"] for r in records}
    assert "gamma" in impls and all({"impl", "layout", "batch", "steps_per_s", "compile_s"} <= set(r) for r in records)
    assert all(r["steps_per_s"] > 0 for r in records)


def test_the_game_describes_its_spaces_and_the_adapter_uses_them():
    from gamma_coop.overcooked import observe
    from gamma_coop.overcooked.pettingzoo_env import OvercookedParallelEnv
    game = Overcooked("cramped_room")
    state = game.reset(jax.random.PRNGKey(0))
    for encoding in ("lossless", "featurized"):
        space = game.observation_space(encoding)
        obs = np.asarray(observe(game, encoding, jax.tree.map(lambda x: x[None], state)))[0, 0]
        assert space.contains(obs), encoding
        assert not space.contains(obs.astype(np.float64) if encoding == "lossless" else obs[:-1])
    assert game.observation_space("lossless").shape == (5, 4, 26)
    assert game.action_space().n == 6 and game.action_space().contains([0, 5])
    assert not game.action_space().contains([6]) and not game.action_space().contains([-1])
    assert not game.action_space().contains([1.0])
    with pytest.raises(ValueError, match="encoding"):
        game.observation_space("pixels")
    adapter = OvercookedParallelEnv("cramped_room", obs="featurized")
    assert adapter.observation_space("agent_0").shape == (96,) and adapter.action_space("agent_0").n == 6


def test_cli_bench_cooperator_times_vmapped_seeds_and_projects_a_stage(tmp_path):
    import json
    out = tmp_path / "c.json"
    result = CliRunner().invoke(app, ["bench", "cooperator", "--presets", "quick", "--partners", "population",
                                      "--seeds", "2", "--stage-steps", "100000", "--json", str(out)])
    assert result.exit_code == 0, result.output
    (r,) = json.loads(out.read_text())
    # the rollout and the whole call are timed apart (one call each): on a busy CPU the share came out 1.016 in CI
    assert (r["seeds"], r["num_envs"], r["stage_steps"]) == (2, 32, 100_000) and 0 < r["rollout_share"] < 1.5
    assert r["stage_s"] == pytest.approx(r["compile_s"] + 2 * 100_000 / r["steps_per_s"])
    assert "projected stage" in result.output

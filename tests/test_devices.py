"""Training's runs split over several devices (rl.loop.over_devices), and the host devices `gamma` asks XLA for."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import typer

from gamma_coop.cli.app import HOST_DEVICES, host_device_flags
from gamma_coop.rl.loop import device_split

# Three runs of a tiny self-play training, written to argv[1] as per-run params (npz), with how many devices the
# trained params live on: run once in a process with two host devices and once in this one (a single device).
TRAIN_THREE_RUNS = """
import json, sys, tempfile
from pathlib import Path
import jax, numpy as np
from gamma_coop.nets import NetConfig
from gamma_coop.overcooked import Overcooked
from gamma_coop.rl.loop import train_runs
from gamma_coop.rl.ppo import SELF_PLAY, PPOConfig, Scenario, make_trainer
cfg = PPOConfig(num_envs=4, num_steps=16, horizon=16, total_steps=4 * 16 * 2 * 2, epochs=1, minibatches=2,
                updates_per_call=2, net=NetConfig(obs="featurized", hidden=(32, 32)))
trainer = make_trainer(cfg, Overcooked("cramped_room", horizon=16), Scenario((SELF_PLAY,)))
result = train_runs(trainer, jax.random.split(jax.random.PRNGKey(0), 3), Path(tempfile.mkdtemp()), {})
leaves = jax.tree.leaves(result.runner.params)
np.savez(sys.argv[1], *[np.asarray(x) for x in leaves])
print(json.dumps({"devices": len(jax.local_devices()), "on": len(leaves[0].sharding.device_set),
                  "shape": list(leaves[0].shape)}))
"""


@pytest.mark.parametrize("runs,devices,split", [(3, 2, (2, 4)), (5, 2, (2, 6)), (4, 2, (2, 4)), (5, 4, (3, 6)),
                                                (1, 2, (1, 1)), (2, 8, (2, 2)), (7, 1, (1, 7))])
def test_runs_are_split_evenly_over_as_few_devices_as_their_largest_share_needs(runs, devices, split):
    assert device_split(runs, devices) == split


def test_gamma_asks_for_the_host_devices_the_environment_names():
    assert host_device_flags({}) is None  # one device unless asked: the numbers of earlier versions
    assert host_device_flags({"GAMMA_HOST_DEVICES": "1"}) is None
    assert host_device_flags({"GAMMA_HOST_DEVICES": "3", "XLA_FLAGS": "--xla_a=1"}) == f"--xla_a=1 {HOST_DEVICES}=3"
    assert host_device_flags({"XLA_FLAGS": f"{HOST_DEVICES}=4", "GAMMA_HOST_DEVICES": "2"}) is None
    for bad in ("two", "0", "-1"):
        with pytest.raises(typer.BadParameter, match="GAMMA_HOST_DEVICES"):
            host_device_flags({"GAMMA_HOST_DEVICES": bad})


def test_runs_split_over_two_host_devices_train_what_one_device_trains(tmp_path):
    script = tmp_path / "train.py"
    script.write_text(TRAIN_THREE_RUNS)
    runs = {}
    for name, devices in (("one", 1), ("two", 2)):
        # the suite's XLA flags kept (conftest: unoptimised backend, a quarter of the compile time)
        env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {HOST_DEVICES}={devices}".strip(),
               "JAX_PLATFORMS": "cpu"}
        done = subprocess.run([sys.executable, str(script), str(tmp_path / f"{name}.npz")], env=env, check=True,
                              capture_output=True, text=True, timeout=300)
        runs[name] = json.loads(done.stdout.strip().splitlines()[-1]), np.load(tmp_path / f"{name}.npz")
    (one, one_params), (two, two_params) = runs["one"], runs["two"]
    assert (one["devices"], one["on"]) == (1, 1)
    assert (two["devices"], two["on"]) == (2, 2), "the runs were not split over the two devices"
    assert one["shape"][0] == two["shape"][0] == 3, "the padding run was not dropped"
    # The same runs: float reassociation in XLA's kernels (another batch size), not another run's numbers.
    for f in one_params.files:
        np.testing.assert_allclose(two_params[f], one_params[f], rtol=0, atol=1e-6, err_msg=f)  # measured: 6e-8


def test_gamma_host_devices_reach_xla_through_the_command(tmp_path):
    out = tmp_path / "bench.json"
    env = {**os.environ, "GAMMA_HOST_DEVICES": "2", "JAX_PLATFORMS": "cpu"}  # gamma adds its flag to the suite's
    subprocess.run([sys.executable, "-m", "gamma_coop.cli", "bench", "cooperator", "--presets", "quick", "--partners",
                    "self-play", "--seeds", "2", "--calls", "1", "--json", str(out)], env=env, check=True,
                   capture_output=True, timeout=300)
    [record] = json.loads(out.read_text())
    assert (record["seeds"], record["devices"]) == (2, 2)

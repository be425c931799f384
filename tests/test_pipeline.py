"""`gamma run` end to end at a tiny size: every stage runs, the report is written, a rerun keeps every stage,
a changed configuration, an interrupted stage and a moved run are refused, and --resume finishes the
interrupted stage."""

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from gamma_coop import tblog
from gamma_coop.cli import app
from gamma_coop.experiment import METHODS, PipelineError, RunConfig, run_experiment

TINY = dict(layout="cramped_room", methods=("FCP", "FCP+GAMMA", "PPO-BC", "GAMMA-HA-DFT", "FCP+GAMMA-Z"), seeds=2,
            fcp_seeds=2, heldout=1, population_steps=1, dataset_episodes=8, vae_epochs=1, vae_width=16,
            finetune_epochs=1, bc_epochs=2, cooperator_steps=1, eval_episodes=2, curve_episodes=2, curve_points=2,
            coverage_episodes=10, ppo_envs=8)


@pytest.mark.slow
def test_tiny_pipeline_end_to_end(tmp_path):
    cfg = RunConfig.for_preset("quick", **TINY)
    results, report = run_experiment(cfg, tmp_path)
    assert list(results["methods"]) == list(TINY["methods"])
    assert set(results["partners"]) == {"heldout", "bc_test"}
    for name, m in results["methods"].items():
        for partner in results["partners"]:
            assert len(m["final"][partner]) == 2, name  # one value per seed
            assert len(m["curve"][partner]) == len(m["curve"]["env_steps"]) == 2
    assert results["methods"]["FCP+GAMMA"]["base"] == "FCP" and results["methods"]["GAMMA-HA-DFT"]["base"] is None
    assert json.loads((tmp_path / "results.json").read_text())["methods"].keys() == results["methods"].keys()
    html = report.read_text()
    assert "FCP+GAMMA &gt; FCP" in html and "data:image/gif;base64" in html and "data:image/png;base64" in html
    assert "GAMMA-HA-DFT &gt; PPO-BC" in html  # tested against the held-out agents only
    assert set(results["vaes"]) == {"fcp", "ha-dft"} and set(results["coverage"]) == {"fcp"}
    assert set(results["coverage"]["fcp"]["references"]) == {"H_heldout", "H_human"}
    assert "Novelty" in html and "(exploitable)" in html
    assert not results["cached_stages"]
    if tblog.available():  # the test extra installs it; the other case is test_tblog's
        from test_tblog import check_tiny_run_scalars
        check_tiny_run_scalars(tmp_path, TINY["vae_epochs"])

    again, _ = run_experiment(cfg, tmp_path)  # everything is kept
    assert set(again["cached_stages"]) == set(again["stages"])
    assert again["methods"]["FCP"]["final"] == results["methods"]["FCP"]["final"]

    with pytest.raises(PipelineError, match="another configuration"):
        run_experiment(RunConfig.for_preset("quick", **{**TINY, "eval_episodes": 4}), tmp_path)

    params = dict(np.load(tmp_path / "cooperators" / "fcp-gamma" / "params.npz"))
    (tmp_path / "stages" / "cooperator-fcp-gamma.json").unlink()  # as if killed before the stage finished
    with pytest.raises(PipelineError, match="--resume"):
        run_experiment(cfg, tmp_path)
    resumed, _ = run_experiment(cfg, tmp_path, resume=True)
    assert "cooperator-fcp-gamma" not in resumed["cached_stages"]
    assert json.loads((tmp_path / "stages" / "cooperator-fcp-gamma.json").read_text())["config"]["job"]["seeds"] == 2
    # it continued from its last checkpoint (all calls done): the same Cooperator, not a new one
    after = np.load(tmp_path / "cooperators" / "fcp-gamma" / "params.npz")
    assert all(np.array_equal(after[k], v) for k, v in params.items())

    moved = shutil.copytree(tmp_path, tmp_path.parent / f"{tmp_path.name}-moved")
    with pytest.raises(PipelineError, match=f"cooperator-fcp: .* was made at {tmp_path}/cooperators/fcp"):
        run_experiment(cfg, moved)  # its stages name what they read by path: refused, not mixed


def test_run_refuses_unknown_methods(tmp_path):
    r = CliRunner().invoke(app, ["run", "--methods", "FCP,NOPE", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "unknown methods NOPE" in r.output


def test_methods_name_the_population_and_vae_they_train_with():
    assert METHODS["GAMMA-HA-FFT"].population() == "fcp" and METHODS["GAMMA-HA-DFT"].population("mep") == "mep"
    assert METHODS["MEP+GAMMA"].population() == "mep"
    assert METHODS["PPO-BC+GAMMA"].population() is None and METHODS["PPO-BC"].population() is None
    assert METHODS["GAMMA-HA-DFT"].needs_human and not METHODS["FCP+GAMMA-Z"].needs_human
    assert [m for m, spec in METHODS.items() if spec.exploits_proxy] == ["PPO-BC", "PPO-BC+GAMMA"]


def test_human_adaptation_fine_tunes_the_mep_vae_when_the_run_trains_mep():
    assert RunConfig.for_preset("quick").human_adaptation_base == "fcp"
    with_mep = RunConfig.for_preset("quick", methods=("MEP", "MEP+GAMMA", "GAMMA-HA-DFT"))
    assert with_mep.human_adaptation_base == "mep"
    assert RunConfig.for_preset("quick", methods=("MEP", "GAMMA-HA-DFT"), ha_base="fcp").human_adaptation_base == "fcp"
    with pytest.raises(ValueError, match="ha_base"):
        RunConfig.for_preset("quick", ha_base="comedi")

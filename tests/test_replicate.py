"""`gamma replicate` end to end at a tiny size: one `gamma run` folder per base seed, each recording its base seed,
the upstream stages redrawn and the human proxy kept, the analysis over base seeds written; bad input refused."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from gamma_coop.cli import app
from gamma_coop.replicate import (ReplicationConfig, compile_summary, parse_base_seeds, parse_hypotheses,
                                  run_replication)

TINY = dict(fcp_seeds=2, heldout=1, population_steps=1, dataset_episodes=8, vae_epochs=1, vae_width=16,
            finetune_epochs=1, bc_epochs=2, cooperator_steps=1, eval_episodes=2, curve_episodes=2, curve_points=2,
            coverage=False, ppo_envs=8)


def test_the_compile_summary_counts_the_stages_that_ran_and_compares_with_the_first_base_seed():
    first = {"base_seed": 2, "compile_s": {"vae": 80.0, "cooperator": 40.0}, "cached_stages": []}
    second = {"base_seed": 3, "compile_s": {"vae": 16.0, "cooperator": 8.0, "kept": 50.0, "never": None},
              "cached_stages": ["kept"]}  # a kept stage's record is from its own run: not this one's compiling
    assert compile_summary([first]) == "base seed 2: 120.0 s compiling in the 2 stages it ran"
    assert compile_summary([first, second]) == ("base seed 3: 24.0 s compiling in the 2 stages it ran "
                                                "(0.20x base seed 2's 120.0 s)")


@pytest.mark.slow
def test_tiny_replication_end_to_end(tmp_path):
    cfg = ReplicationConfig("cramped_room", (0, 1), ("FCP", "FCP+GAMMA"), (("FCP+GAMMA", "FCP"),), seeds=2,
                            sizes=TINY)
    analysis, report = run_replication(cfg, tmp_path)
    documents = [json.loads((tmp_path / f"base{b}" / "results.json").read_text()) for b in (0, 1)]
    assert [d["base_seed"] for d in documents] == [0, 1]

    def params(b, artifact):
        return dict(np.load(tmp_path / f"base{b}" / artifact / "params.npz"))
    fcp0, fcp1 = params(0, "populations/fcp"), params(1, "populations/fcp")
    assert any(not np.array_equal(fcp0[k], fcp1[k]) for k in fcp0)  # a new population per base seed
    proxy0, proxy1 = params(0, "bc/bc_test"), params(1, "bc/bc_test")
    assert all(np.array_equal(proxy0[k], proxy1[k]) for k in proxy0)  # the same human proxy

    saved = json.loads((tmp_path / "replication.json").read_text())
    assert saved["base_seeds_done"] == [0, 1] and set(saved["partners"]) == {"heldout", "bc_test"}
    (row,) = saved["partners"]["bc_test"]
    d = [np.mean(doc["methods"]["FCP+GAMMA"]["final"]["bc_test"]) - np.mean(doc["methods"]["FCP"]["final"]["bc_test"])
         for doc in documents]
    assert [r["d"] for r in row["per_base_seed"]] == pytest.approx(d)
    assert "paired t" in report.read_text() and (tmp_path / "report" / "effects.png").exists()
    # every stage records its compile seconds. Their ratio is not asserted: it depends on what compiled before in
    # this process's cache. Run alone with a cold cache on the 2-core VM, base seed 0 compiled 148.7 s and base seed
    # 1 9.8 s (0.07x); in the whole suite, where earlier tests had warmed the cache, 15.7 s and 10.6 s.
    compiled = [sum(saved["compile_s"][b].values()) for b in ("0", "1")]
    assert set(saved["compile_s"]["0"]) == set(documents[0]["stages"]) and all(c > 0 for c in compiled), compiled

    again, _ = run_replication(cfg, tmp_path)  # every stage kept, the same analysis
    assert json.dumps(again["partners"], sort_keys=True) == json.dumps(analysis["partners"], sort_keys=True)


def test_base_seeds_and_hypotheses_parse_or_are_refused():
    assert parse_base_seeds("0-3,8") == (0, 1, 2, 3, 8) and parse_base_seeds("5") == (5,)
    assert parse_hypotheses("FCP+GAMMA>FCP, GAMMA-HA-DFT>FCP") == (("FCP+GAMMA", "FCP"), ("GAMMA-HA-DFT", "FCP"))
    for bad in ("", "a-b", "-3"):
        with pytest.raises(ValueError, match="base seeds"):
            parse_base_seeds(bad)
    with pytest.raises(ValueError, match="unknown method NOPE"):
        parse_hypotheses("NOPE>FCP")
    with pytest.raises(ValueError, match="at least two base seeds"):
        ReplicationConfig("cramped_room", (0,))
    with pytest.raises(ValueError, match="does not train"):
        ReplicationConfig("cramped_room", (0, 1), ("FCP",), (("FCP+GAMMA", "FCP"),))


def test_replicate_refuses_bad_input_before_any_work(tmp_path):
    runner = CliRunner()
    for args, message in ((["--base-seeds", "0"], "at least two base seeds"),
                          (["--hypotheses", "FCP>FCP+GAMMA", "--methods", "FCP"], "does not train"),
                          (["--methods", "FCP,NOPE"], "unknown methods NOPE"),
                          (["--vae-schedule", "nope"], "schedule")):
        r = runner.invoke(app, ["replicate", "--out", str(tmp_path / "out"), *args])
        assert r.exit_code == 2 and message in r.output, (args, r.output)
    assert not (tmp_path / "out").exists()

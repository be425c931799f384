import pickle

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from gamma_coop.cli import app
from gamma_coop.data import human, load_trajectories, replay_states
from gamma_coop.overcooked import Overcooked


@pytest.mark.slow
def test_verify_human_replays_every_transition():
    result = CliRunner().invoke(app, ["data", "verify-human"])
    assert result.exit_code == 0, result.output
    assert "transitions: 91102/91102 matched\ntrials: 76/76 matched" in result.output


def test_split_sizes_and_layout_mapping():
    trials = human.load_human_trials("test")
    assert len(trials) == 37 and sum(len(t.actions) for t in trials) == 44373
    counts = {}
    for t in trials:
        counts[t.data_layout] = counts.get(t.data_layout, 0) + 1
    assert counts == {"cramped_room": 8, "asymmetric_advantages": 8, "coordination_ring": 8, "random0": 6,
                      "random3": 7}
    assert {t.layout for t in trials if t.data_layout == "random3"} == {"counter_circuit_o_1order"}


def test_convert_keeps_split_and_replays(tmp_path):
    paths = human.convert(tmp_path)
    train, test = (load_trajectories(p) for p in paths)
    assert len(train) == 39 and len(test) == 37
    assert {t.meta["split"] for t in train} == {"train"} and {t.meta["split"] for t in test} == {"test"}
    t = test[0]
    _, rewards, _ = replay_states(Overcooked(t.layout, "old"), t.start, t.actions)
    np.testing.assert_array_equal(np.asarray(rewards), t.rewards)
    assert paths[0].stat().st_size < 1_000_000


def test_malformed_row_names_trial_and_row(tmp_path):
    frame = pd.read_pickle(human.human_data_dir() / "clean_test_trials.pickle")
    rows = frame[frame.layout_name == "cramped_room"].head(30).copy()
    rows.iloc[17, rows.columns.get_loc("joint_action")] = "[[0, 7], 'INTERACT']"
    path = tmp_path / "bad.pickle"
    with open(path, "wb") as fh:
        pickle.dump(rows, fh)
    worker = rows.workerid_num.iloc[0]
    with pytest.raises(human.HumanDataError, match=f"trial cramped_room/worker {worker}, row 17: unknown action"):
        human.load_human_trials("test", path)

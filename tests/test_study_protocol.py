"""The protocol: counterbalanced round orders, the pages, answer validation, and configs refused with one clear
message (unknown agents and layouts, path traversal, typos)."""

from collections import Counter

import pytest

from gamma_coop.study.config import StudyConfigError, load_config, parse_config
from gamma_coop.study.protocol import (AnswerError, balanced_latin_square, conditions_for, steps_for,
                                       validate_answers)
from study_support import study_data


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_balanced_latin_square(n):
    rows = balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for position in range(n):                      # each condition equally often in each position
        assert set(Counter(row[position] for row in rows).values()) == {len(rows) // n}
    follows = Counter((row[i], row[i + 1]) for row in rows for i in range(n - 1))
    assert len(follows) == n * (n - 1)             # each condition follows every other ...
    assert len(set(follows.values())) == 1         # ... equally often


def _config(tmp_path, **rounds):
    data = study_data(tmp_path / "db.sqlite")
    data["agents"] += [{"name": "north", "source": "scripted:N"}, {"name": "interact", "source": "scripted:interact"}]
    data["rounds"] = {"layouts": ["cramped_room"], **rounds}
    return parse_config(data, tmp_path)


def test_orders_are_counterbalanced_and_seeded(tmp_path):
    config = _config(tmp_path)
    orders = [conditions_for(config, k) for k in range(4)]
    assert orders == [conditions_for(config, k) for k in range(4)]             # deterministic
    for position in range(4):
        assert len({order[position].agent for order in orders}) == 4
    assert conditions_for(config, 4) == orders[0]                              # the square repeats
    reseeded = parse_config({**study_data(tmp_path / "db.sqlite", seed=7), "agents": config.model_dump()["agents"],
                             "rounds": {"layouts": ["cramped_room"]}}, tmp_path)
    assert [conditions_for(reseeded, k) for k in range(4)] != orders           # the seed maps conditions


def test_one_layout_per_participant(tmp_path):
    config = _config(tmp_path, layouts=["cramped_room", "coordination_ring"], layouts_per_participant="one",
                     agents=["random", "stay"])
    layouts = [{c.layout for c in conditions_for(config, k)} for k in range(4)]
    assert layouts == [{"cramped_room"}, {"coordination_ring"}] * 2
    assert conditions_for(config, 0) != conditions_for(config, 2)              # the next row of the square


def test_pages_in_order(tmp_path):
    config = _config(tmp_path, agents=["random", "stay"])
    kinds = [s.kind for s in steps_for(config, conditions_for(config, 0))]
    assert kinds == ["consent", "instructions", "practice", "game", "survey", "attention", "game", "survey",
                     "final", "done"]


def test_answers_are_validated(tmp_path):
    config = _config(tmp_path, agents=["random"])
    steps = steps_for(config, conditions_for(config, 0))
    survey = next(s for s in steps if s.kind == "survey")
    good = {"coordination": 5, "adapted": 1, "humanlike": 3, "frustrating": 2}
    assert validate_answers(survey, good) == good
    for bad, message in [({**good, "adapted": 6}, "adapted: choose one of 1..5"),
                         ({**good, "adapted": True}, "adapted: choose one of 1..5"),
                         ({**good, "adapted": "3"}, "adapted: choose one of 1..5"),
                         ({k: v for k, v in good.items() if k != "frustrating"}, "please answer"),
                         ({**good, "extra": 1}, "unknown questions: extra"),
                         ([1, 2], "answers must be an object")]:
        with pytest.raises(AnswerError, match=message):
            validate_answers(survey, bad)
    consent, final = steps[0], next(s for s in steps if s.kind == "final")
    with pytest.raises(AnswerError, match="agree"):
        validate_answers(consent, {"agree": False})
    assert validate_answers(final, {}) == {}                                   # free text is optional
    with pytest.raises(AnswerError, match="at most 2000"):
        validate_answers(final, {"final0": "x" * 2001})


@pytest.mark.parametrize("change, message", [
    (lambda d: d["rounds"].update(agents=["ghost"]), "unknown agent 'ghost'"),
    (lambda d: d["rounds"].update(layouts=["../../etc/passwd"]), "unknown layout '../../etc/passwd'"),
    (lambda d: d["rounds"].update(layouts=["/tmp/x.layout"]), "unknown layout"),
    (lambda d: d["agents"].append({"name": "evil", "source": "population:../../etc"}), "outside the allowed agent roots"),
    (lambda d: d["agents"].append({"name": "evil", "source": "population:/etc"}), "outside the allowed agent roots"),
    (lambda d: d["agents"].append({"name": "x", "source": "population:runs/a:../b"}), "bad member id"),
    (lambda d: d["agents"].append({"name": "x", "source": "pickle:model.pkl"}), "unknown kind 'pickle'"),
    (lambda d: d["agents"].append({"name": "x", "source": "scripted:dance"}), "scripted agents are"),
    (lambda d: d["agents"].append({"name": "../x", "source": "scripted:stay"}), "agent name"),
    (lambda d: d["study"].update(tick_ms=0), "tick_ms"),
    (lambda d: d["study"].update(tickms=150), "tickms: Extra inputs are not permitted"),
    (lambda d: d["attention"].update(after_round=9), "after_round = 9"),
])
def test_bad_configs_are_refused(tmp_path, change, message):
    data = study_data(tmp_path / "db.sqlite")
    change(data)
    with pytest.raises(StudyConfigError, match=message):
        parse_config(data, tmp_path)


def test_config_files(tmp_path):
    (tmp_path / "bad.toml").write_text("[study\n")
    with pytest.raises(StudyConfigError, match="bad.toml: not valid TOML"):
        load_config(tmp_path / "bad.toml")
    with pytest.raises(StudyConfigError, match="no such config file"):
        load_config(tmp_path / "missing.toml")
    (tmp_path / "runs").mkdir()
    (tmp_path / "ok.toml").write_text('[study]\ndatabase = "sqlite:///s.db"\n[[agents]]\nname = "a"\n'
                                      'source = "population:runs/fcp:s0-final"\n[rounds]\nlayouts = ["random3"]\n')
    config = load_config(tmp_path / "ok.toml")
    assert config.database_url == f"sqlite:///{(tmp_path / 's.db').resolve()}"   # relative to the config file
    assert config.layouts == ["random3"]
    assert [c.layout for c in conditions_for(config, 0)] == ["counter_circuit_o_1order"]


def test_example_config_is_the_papers_study():
    """examples/study.toml is the paper's study on cramped_room: FCP, FCP+GAMMA and GAMMA-HA-DFT from the zoo in
    counterbalanced rounds, each followed by the four Likert questions; every agent it names loads."""
    from pathlib import Path
    from gamma_coop.study.agents import load_agent
    config = load_config(Path(__file__).parent.parent / "examples" / "study.toml")
    assert config.rounds.layouts == ["cramped_room"]
    assert sorted(config.agent(name).source for name in config.round_agents) == [
        "zoo:cramped_room/FCP", "zoo:cramped_room/FCP+GAMMA", "zoo:cramped_room/GAMMA-HA-DFT"]
    orders = [[c.agent for c in conditions_for(config, k)] for k in range(6)]
    for position in range(3):  # over a block of participants each agent plays in each position equally often
        assert sorted(order[position] for order in orders) == sorted(config.round_agents * 2)
    steps = steps_for(config, conditions_for(config, 0))
    surveys = [step for step in steps if step.kind == "survey"]
    assert len(surveys) == 3
    assert all([q.key for q in step.questions] == ["coordination", "adapted", "humanlike", "frustrating"]
               for step in surveys)
    for agent in config.agents:  # trained agents from the zoo, usable on a fresh install
        if agent.source != "human":
            loaded = load_agent(config.parsed_source(agent.name), agent.source)
            assert loaded.layout in (None, *config.layouts), (agent.source, loaded.layout)
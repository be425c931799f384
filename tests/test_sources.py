"""Partner sources: one grammar (parse and print back), and loading each kind as a Partner with the right
identities; the errors name the source."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from factories import tiny_population
from gamma_coop.overcooked import INTERACT
from gamma_coop.sources import PartnerSource, SourceError


@pytest.mark.parametrize("spec, parsed", [
    ("population:runs/fcp", PartnerSource("population", "runs/fcp")),
    ("population:runs/fcp:s0-final", PartnerSource("population", "runs/fcp", "s0-final")),
    ("population:runs/fcp:heldout", PartnerSource("population", "runs/fcp", "heldout")),
    ("vae:runs/v", PartnerSource("vae", "runs/v", "prior")),
    ("vae:runs/v:human", PartnerSource("vae", "runs/v", "human")),
    ("scripted:random", PartnerSource("scripted", "", "random")),
    ("scripted:STAY", PartnerSource("scripted", "", "STAY")),
    ("human", PartnerSource("human")),
])
def test_specs_parse_and_print_back(spec, parsed):
    assert PartnerSource.parse(spec) == parsed
    assert PartnerSource.parse(str(parsed)) == parsed
    assert str(parsed) == (spec if spec != "vae:runs/v" else "vae:runs/v:prior")


@pytest.mark.parametrize("bad, message", [
    ("runs/fcp", "unknown kind 'runs/fcp'"), ("bc:", "unknown kind 'bc'"), ("zoo:x", "'x' does not ship"),
    ("population:", "expected population:DIR"), ("vae:", "expected vae:DIR"), ("human:x", "expected human"),
    ("population:runs/a:../b", "bad member id"), ("population::s0", "no directory"),
])
def test_bad_specs_are_one_error_naming_them(bad, message):
    with pytest.raises(SourceError, match="partner source") as err:
        PartnerSource.parse(bad)
    assert message in str(err.value)


def test_a_bare_directory_is_a_population_where_the_caller_says_so():
    assert PartnerSource.parse("runs/fcp:s1-mid", bare="population") == PartnerSource("population", "runs/fcp",
                                                                                        "s1-mid")


@pytest.fixture
def population_dir(tmp_path):
    return tiny_population(tmp_path / "pop", "fcp", returns=(1.0, 5.0, 9.0))


@pytest.mark.parametrize("which, default, identities", [
    ("", "train", ("a", "b")), ("", "all", ("a", "b", "c")), ("heldout", "train", ("c",)), ("b", "train", ("b",)),
])
def test_a_population_source_loads_the_members_it_names(population_dir, which, default, identities):
    loaded = PartnerSource("population", str(population_dir), which).load(default=default)
    assert loaded.identities == identities
    assert loaded.partner.num_identities == len(identities)
    assert jax.tree.leaves(loaded.params)[0].shape[0] == len(identities)
    assert (loaded.layout, loaded.dynamics, loaded.horizon) == ("cramped_room", "old", 400)
    first = loaded.population.members[loaded.population.indices(identities[0])[0]]
    kernel = lambda params: np.asarray(jax.tree.leaves(params)[0])
    np.testing.assert_array_equal(kernel(loaded.params)[0],
                                  kernel(loaded.population.params)[["a", "b", "c"].index(first.id)])
    assert loaded.population.best_member() == 1  # the best final member not held out


def test_load_errors_name_the_source(population_dir, tmp_path):
    with pytest.raises(SourceError, match=r"partner source 'population:.*pop:nope': .*no member 'nope'"):
        PartnerSource("population", str(population_dir), "nope").load()
    with pytest.raises(SourceError, match="not a population"):
        PartnerSource("population", str(tmp_path / "missing")).load()
    with pytest.raises(SourceError, match="scripted agents are random or one of"):
        PartnerSource("scripted", "", "dance").load()
    with pytest.raises(SourceError, match="not loaded"):
        PartnerSource("human").load()
    with pytest.raises(ValueError, match="agents of cramped_room, not of coordination_ring"):
        PartnerSource("population", str(population_dir)).load().check_layout("coordination_ring")


def test_a_scripted_source_plays_its_action():
    loaded = PartnerSource.parse("scripted:interact").load()
    params = loaded.partner.select(loaded.params, 0)
    state = loaded.partner.init(params, jax.random.PRNGKey(0))
    action, _ = loaded.partner.act(params, state, jnp.zeros(96), jax.random.PRNGKey(1))
    assert int(action) == INTERACT and loaded.layout is None


def test_every_route_gives_one_agent_form(population_dir):
    """Population.agent, sources.load, the study's load_agent and vae_agent all return partners.Agent, with the
    identities' names and the game they were trained on."""
    from gamma_coop.partners import Agent
    from gamma_coop.partners.population import load_population
    from gamma_coop.sources import load
    from gamma_coop.study.agents import check_source, load_agent
    pop = load_population(population_dir)
    routes = {"Population.agent": pop.agent("train"), "sources.load": load(f"population:{population_dir}:train"),
              "study": load_agent(check_source(f"population:{population_dir.name}:train", population_dir.parent,
                                               [population_dir.parent]), f"population:{population_dir.name}:train")}
    for route, agent in routes.items():
        assert type(agent) is Agent, route
        assert agent.identities == tuple(m.id for m in pop.members if not m.heldout), route
        assert (agent.layout, agent.dynamics, agent.horizon) == (pop.layout, pop.dynamics, pop.horizon), route
        assert agent.description == {"method": pop.method, "members": list(agent.identities)}, route
    assert routes["study"].source == f"population:{population_dir.name}:train"  # as the config names it


def _count_parses_and_loads(monkeypatch) -> dict:
    """Counts of PartnerSource.parse and PartnerSource.load calls, and of population artifacts read."""
    from gamma_coop import sources
    calls = {"parse": 0, "load": 0, "population": 0}
    parse, load, read = sources.PartnerSource.parse.__func__, sources.PartnerSource.load, sources.load_population

    def counted(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
        return wrapper
    monkeypatch.setattr(sources.PartnerSource, "parse", classmethod(counted("parse", parse)))
    monkeypatch.setattr(sources.PartnerSource, "load", counted("load", load))
    monkeypatch.setattr(sources, "load_population", counted("population", read))
    return calls


def test_gamma_eval_parses_and_loads_each_agent_once(monkeypatch):
    from typer.testing import CliRunner

    from gamma_coop.cli.app import app
    calls = _count_parses_and_loads(monkeypatch)
    r = CliRunner().invoke(app, ["eval", "--a", "zoo:cramped_room/FCP+GAMMA", "--b", "zoo:cramped_room/bc_test",
                                 "--episodes", "2"])
    assert r.exit_code == 0, r.output
    assert calls == {"parse": 2, "load": 2, "population": 2}


def test_gamma_play_parses_and_loads_its_agent_once(monkeypatch, tmp_path):
    """gamma play reads the agent's layout off its manifest and hands the parsed source to the study's config."""
    pytest.importorskip("fastapi")
    from typer.testing import CliRunner

    from gamma_coop.cli.app import app
    from gamma_coop.study import cli as study_cli
    monkeypatch.setattr(study_cli, "_serve", lambda *args, **kwargs: None)  # everything but the server
    calls = _count_parses_and_loads(monkeypatch)
    r = CliRunner().invoke(app, ["play", "--agent", "zoo:cramped_room/bc_test", "--no-open",
                                 "--db", str(tmp_path / "play.db")])
    assert r.exit_code == 0, r.output
    assert "on cramped_room" in r.output and calls == {"parse": 1, "load": 1, "population": 1}


def test_a_studys_agents_are_parsed_and_loaded_once(monkeypatch, population_dir):
    from gamma_coop.study.config import parse_config
    from gamma_coop.study.pool import AgentPool
    calls = _count_parses_and_loads(monkeypatch)
    config = parse_config({"study": {"agent_roots": ["."]}, "rounds": {"layouts": ["cramped_room"]},
                           "agents": [{"name": "fcp", "source": f"population:{population_dir.name}"},
                                      {"name": "random", "source": "scripted:random"}]}, population_dir.parent)
    pool = AgentPool(config)
    pool.prepare()
    assert set(pool.agents) == {"fcp", "random"}
    assert calls == {"parse": 2, "load": 2, "population": 1}


def test_the_layout_of_a_source_is_read_off_its_manifest_without_loading_it(population_dir, monkeypatch):
    from gamma_coop import sources
    monkeypatch.setattr(sources, "load_population", lambda path: pytest.fail("gamma play loads the agent once"))
    assert PartnerSource.parse(f"population:{population_dir}").trained_on() == "cramped_room"
    assert PartnerSource.parse("scripted:random").trained_on() is None
    with pytest.raises(SourceError, match="not a population"):
        PartnerSource("population", str(population_dir / "missing")).trained_on()

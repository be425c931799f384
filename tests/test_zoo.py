"""The zoo: agents copied from a grid play exactly as their originals, are named zoo:LAYOUT/METHOD everywhere
an agent is named, and `gamma zoo list` shows what ships."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from typer.testing import CliRunner

from factories import tiny_population
from gamma_coop.artifacts import method_slug
from gamma_coop.cli import app
from gamma_coop.evaluation import cooperators
from gamma_coop.evaluation.cooperators import evaluate_cooperator
from gamma_coop.experiment.methods import METHODS
from gamma_coop.grid import GRID_METHODS
from gamma_coop.nets.policy import NetConfig, PolicyNet, without_critic
from gamma_coop.overcooked.layouts import PAPER_LAYOUTS
from gamma_coop.partners.population import load_population
from gamma_coop.sources import PartnerSource, SourceError
from gamma_coop.zoo import AGENTS, ZooError, zoo_builds, zoo_index, zoo_path
from gamma_coop.zoo.build import as_float16, build_zoo, check_states, half_is_safe, rounding_effect


EPISODES = 2


def _grid(tmp_path, layout="cramped_room", methods=("FCP+GAMMA", "FCP"), grid="grid"):
    """A grid folder as `gamma grid` leaves it, with one layout's results (members a, b, c of a tiny population)."""
    coop = tiny_population(tmp_path / "pops" / grid / layout / "coop", method="cooperator", layout=layout)
    proxy = tiny_population(tmp_path / "pops" / grid / layout / "bc", "bc", layout=layout)
    (coop / "evaluation.json").write_text(json.dumps({"members": ["a", "b", "c"]}))
    finals = {"FCP+GAMMA": {"heldout": [10.0, 20.0, 30.0], "bc_test": [1.0, 2.0, 3.0]},
              "FCP": {"heldout": [0.0, 0.0, 0.0]}, "MEP": {"heldout": [5.0, 5.0, 5.0]}}
    results = {"layout": layout, "preset": "quick", "seeds": 3,
               "methods": {method: {"path": str(coop), "final": finals[method]} for method in methods},
               "partner_sources": {"bc_test": {"path": str(proxy), "members": "all"}}}
    (tmp_path / grid / layout / "stages").mkdir(parents=True)
    (tmp_path / grid / layout / "results.json").write_text(json.dumps(results))
    for method in methods:  # the run's evaluation: its partners, episodes and seed
        (tmp_path / grid / layout / "stages" / f"evaluation-{method_slug(method)}.json").write_text(json.dumps(
            {"config": {"episodes": EPISODES, "curve_episodes": EPISODES, "seed": 3,
                        "evaluators": {"bc_test": [str(proxy), "all"]}}}))
    return tmp_path / grid, coop, proxy


def test_the_critic_is_zeroed_and_the_actions_are_unchanged():
    net = NetConfig(obs="featurized", hidden=(8,))
    params = PolicyNet(net).init(jax.random.PRNGKey(0), jnp.zeros((1, 1)), jnp.zeros((1, 96)), jnp.ones(1, bool))
    obs = jax.random.normal(jax.random.PRNGKey(1), (4, 96))
    _, logits, values = PolicyNet(net).apply(params, jnp.zeros((4, 1)), obs, jnp.ones(4, bool))
    _, logits0, values0 = PolicyNet(net).apply(without_critic(params), jnp.zeros((4, 1)), obs, jnp.ones(4, bool))
    np.testing.assert_array_equal(logits0, logits)
    assert not np.any(np.asarray(values0)) and np.any(np.asarray(values))


def test_a_zoo_is_built_from_a_grid_and_its_agents_load_by_name(tmp_path, monkeypatch):
    grid, coop, proxy = _grid(tmp_path)
    manifest = json.loads((coop / "manifest.json").read_text())
    (coop / "manifest.json").write_text(json.dumps({**manifest, "code_version": "0.1.0+trained"}))  # another commit
    results = json.loads((grid / "cramped_room" / "results.json").read_text())
    results["methods"]["FCP"]["exploits_proxy"] = True  # as a results document marks PPO-BC
    (grid / "cramped_room" / "results.json").write_text(json.dumps(results))
    measured = []  # (agent folder's files, partners, episodes, seed) of every evaluation, then its result

    def spy(path, partners, **kw):
        result = evaluate_cooperator(path, partners, **kw)
        files = {f.name: f.read_bytes() for f in Path(path).iterdir()}
        measured.append((files, {k: (Path(a.population.path), a.identities) for k, a in partners.items()}, kw,
                         result["final"]))
        return result
    monkeypatch.setattr(cooperators, "evaluate_cooperator", spy)
    index = build_zoo(grid, tmp_path / "zoo", member="b", command="gamma zoo build --grid grid")
    names = [e["name"] for e in index["entries"]]
    assert names == ["cramped_room/FCP+GAMMA", "cramped_room/FCP", "cramped_room/bc_test"]  # every method, the proxy
    assert index["layouts"] == ["cramped_room"]
    entry = index["entries"][0]
    assert entry["member"] == "b" and entry["grid_measured"] == {"heldout": 20.0, "bc_test": 2.0}
    assert [e.get("exploits_proxy", False) for e in index["entries"]] == [False, True, False]
    # measured again: the shipped agent, with the run's evaluation partners, episodes and seed
    files, partners, kw, final = measured[0]
    assert files == {f.name: f.read_bytes() for f in zoo_path("cramped_room/FCP+GAMMA", tmp_path / "zoo").iterdir()}
    assert partners == {"bc_test": (proxy, ("a", "b", "c"))}
    assert kw == {"episodes": EPISODES, "curve_episodes": EPISODES, "seed": 3}
    assert entry["measured"] == {"bc_test": round(final["bc_test"][0], 2)}
    copied = load_population(zoo_path("cramped_room/FCP+GAMMA", tmp_path / "zoo"))
    original = load_population(coop)
    assert [m.id for m in copied.members] == ["b"] and copied.method == "cooperator"
    def actor(tree):
        return {k: v for k, v in tree["params"].items() if k not in ("critic", "Dense_1")}
    assert entry["stored_as"] == copied.manifest["stored_as"] == "float16"  # it changes no action here
    assert copied.manifest["zoo"]["float16_check"]["greedy_changed"] == 0
    for got, want in zip(jax.tree.leaves(actor(copied.params)), jax.tree.leaves(actor(original.params))):
        assert got.dtype == np.float32  # stored as float16, played in float32
        np.testing.assert_array_equal(got[0], np.asarray(want[1], np.float16).astype(np.float32))  # member b's actor
    assert copied.manifest["zoo"]["from"] == str(coop)
    assert copied.manifest["zoo"]["trained_by"] == entry["trained_by"] == "0.1.0+trained"
    assert [m.id for m in load_population(zoo_path("cramped_room/bc_test", tmp_path / "zoo")).members] == ["a"]
    assert zoo_index(tmp_path / "zoo")["builds"][0]["command"] == "gamma zoo build --grid grid"
    with pytest.raises(ZooError, match="'cramped_room/MEP' does not ship; the zoo has cramped_room/FCP"):
        zoo_path("cramped_room/MEP", tmp_path / "zoo")
    with pytest.raises(ZooError, match="no member 'z'"):
        build_zoo(grid, tmp_path / "zoo2", member="z")
    with pytest.raises(ZooError, match="no LAYOUT/results.json"):
        build_zoo(tmp_path / "coop", tmp_path / "zoo3")


def test_a_zoo_grows_layout_by_layout(tmp_path):
    """A build replaces the layouts it takes, whole (no agent of the earlier build stays), and keeps the others
    with their build record."""
    zoo = tmp_path / "zoo"
    first, _, _ = _grid(tmp_path, "cramped_room", methods=("FCP+GAMMA", "FCP"), grid="first")
    build_zoo(first, zoo, member="b", command="first build")
    second, _, _ = _grid(tmp_path, "coordination_ring", methods=("FCP",), grid="second")
    _grid(tmp_path, "cramped_room", methods=("MEP",), grid="second")
    index = build_zoo(second, zoo, member="b", command="second build", layouts=["coordination_ring"])
    assert index["layouts"] == ["coordination_ring", "cramped_room"]
    assert [(b["command"], b["layouts"]) for b in index["builds"]] == [("first build", ["cramped_room"]),
                                                                      ("second build", ["coordination_ring"])]
    assert {e["name"] for e in index["entries"]} == {"cramped_room/FCP+GAMMA", "cramped_room/FCP",
                                                      "cramped_room/bc_test", "coordination_ring/FCP",
                                                      "coordination_ring/bc_test"}
    for entry in index["entries"]:
        assert load_population(zoo_path(entry["name"], zoo)).layout == entry["layout"]
    # cramped_room again, from the second grid, which trained only MEP there
    index = build_zoo(second, zoo, member="b", command="third build", layouts=["cramped_room"])
    assert [(b["command"], b["layouts"]) for b in index["builds"]] == [("second build", ["coordination_ring"]),
                                                                      ("third build", ["cramped_room"])]
    assert sorted(path.name for path in (zoo / "cramped_room").iterdir()) == ["bc_test", "mep"]
    assert sorted(p.name for p in zoo.iterdir()) == ["coordination_ring", "cramped_room", "index.json"]
    with pytest.raises(ZooError, match="no finished grid run for forced_coordination"):
        build_zoo(second, zoo, layouts=["forced_coordination"])
    assert zoo_index(zoo) == index  # a refused build leaves the zoo as it was


def test_the_shipped_zoo_plays_wherever_an_agent_is_named():
    index = zoo_index()
    assert index["entries"], "the package ships zoo agents"
    for entry in index["entries"]:
        loaded = PartnerSource.parse(f"zoo:{entry['name']}").load()
        assert loaded.layout == entry["layout"] and len(loaded.identities) == 1
        assert str(loaded.source) == f"zoo:{entry['name']}"
    with pytest.raises(SourceError, match="does not ship"):
        PartnerSource.parse("zoo:no_such_layout/FCP")
    from gamma_coop.cli.common import agent
    played, member = agent(f"zoo:{index['entries'][0]['name']}")  # what gamma eval --a / --b take
    assert played.identities[member] == index["entries"][0]["member"]
    r = CliRunner().invoke(app, ["zoo", "list"])
    assert r.exit_code == 0 and all(f"zoo:{e['name']}" in r.output for e in index["entries"]), r.output
    assert all(build["code_version"] in r.output for build in zoo_builds(index))  # what made each layout's agents
    exploiting = [e for e in index["entries"] if e.get("exploits_proxy")]
    assert {e["method"] for e in exploiting} <= {"PPO-BC", "PPO-BC+GAMMA"}
    assert r.output.count("†") == (len(exploiting) + 1 if exploiting else 0)  # each one's proxy return, the key


NO_HUMAN_DATA = {"multi_strategy_counter"}  # the 2019 human data covers the other five layouts (DESIGN.md)


def test_the_shipped_zoo_holds_every_grid_method_on_every_layout_in_under_3_mb():
    """Issue 31: seed 0 of every method the grid trains on each of the six layouts (those needing human data, and
    the proxy bc_test, where it exists), in under 3 MB of package files."""
    index = zoo_index()
    shipped = {(e["layout"], e["method"]) for e in index["entries"]}
    for layout in PAPER_LAYOUTS:
        human = layout not in NO_HUMAN_DATA
        expected = {m for m in GRID_METHODS if human or not METHODS[m].needs_human} | ({"bc_test"} if human else set())
        assert {m for l, m in shipped if l == layout} == expected, layout
    size = sum(f.stat().st_size for f in AGENTS.rglob("*") if f.is_file())
    assert size < 3_000_000, f"the zoo takes {size:,} bytes"
    assert sum(e["bytes"] for e in index["entries"]) + (AGENTS / "index.json").stat().st_size == size  # as listed


def test_float16_storage_changes_no_action_of_the_shipped_agents_on_states_of_every_layout():
    """On the fixed check states of each layout (800 observations), storing a shipped agent's parameters as float16
    moves no action's probability by more than the tolerance and changes no greedy action beyond ties; rounding
    them to quarters (far coarser) changes hundreds, so the check can see a precision that is too low."""
    index = zoo_index()
    first_per_layout = {e["layout"]: e for e in reversed(index["entries"])}  # one agent per layout
    assert len(first_per_layout) == 6
    for layout, entry in first_per_layout.items():
        pop = load_population(zoo_path(entry["name"]))
        params = jax.tree.map(lambda p: p[0], pop.params)
        states = check_states(layout, pop.dynamics, pop.net.obs)
        half = rounding_effect(pop.net, params, as_float16(params), states)
        assert half["states"] == 800 and half_is_safe(half), (entry["name"], half)
        coarse = rounding_effect(pop.net, params, jax.tree.map(lambda p: jnp.round(p * 4) / 4, params), states)
        assert coarse["greedy_changed"] > 50 and not half_is_safe(coarse), (entry["name"], coarse)

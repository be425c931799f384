"""The zoo: trained agents shipped inside the package, so that a fresh install can play and run a study without
training anything.

    gamma zoo list                                   what ships, and the returns measured for it
    gamma play --agent zoo:counter_circuit_o_1order/FCP+GAMMA
    source = "zoo:cramped_room/bc_test"              (an agent of a study config)

Each entry is a one-member population (`gamma_coop.partners.population`) taken from a finished `gamma grid`
run: seed 0 of a Cooperator, or the human proxy (`bc_test`, BC on the 2019 test split). Its critic is zeroed
(actions never read it; see `nets.policy.without_critic`) and its file compressed, so the zoo stays small.
`agents/index.json` lists the entries with the grid's configuration, the command that made the zoo and the
returns the grid measured for that seed against each of its evaluation partners.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.artifacts import atomic_write_bytes, code_version, method_slug
from gamma_coop.nets.policy import NetConfig, PolicyNet, without_critic
from gamma_coop.overcooked import NUM_ACTIONS, Overcooked, observe
from gamma_coop.partners.population import load_population, save_population

AGENTS = Path(__file__).parent / "agents"
INDEX = "index.json"
ZOO_METHODS = ("FCP+GAMMA", "GAMMA-HA-DFT")   # the Cooperators shipped; the proxy comes with each human layout
PROXY = "bc_test"
_POPULATION_KEYS = {"format", "method", "layout", "dynamics", "horizon", "net", "members", "config",
                    "code_version", "created", "stored_as"}


HALF_TOLERANCE = 0.01  # the most float16 storage may move any action's probability on the check states
TIE = 1e-3  # a greedy action that flips between two actions this close in probability is a tie, not a change
CHECK_ENVS, CHECK_STEPS = 16, 25  # the check states: random play from random starts and objects, fixed seed


class ZooError(ValueError):
    """A zoo name that does not ship, or a grid the zoo cannot be built from."""


def zoo_index(root: Path = AGENTS) -> dict:
    path = Path(root) / INDEX
    return json.loads(path.read_text()) if path.exists() else {"entries": []}


def zoo_path(name: str, root: Path = AGENTS) -> Path:
    """The artifact folder of a zoo entry, LAYOUT/METHOD (e.g. cramped_room/FCP+GAMMA)."""
    entries = {e["name"]: e for e in zoo_index(root)["entries"]}
    if name not in entries:
        raise ZooError(f"{name!r} does not ship; the zoo has {', '.join(entries) or 'no agents'} (gamma zoo list)")
    return Path(root) / entries[name]["folder"]


def build_zoo(grid: Path, out: Path = AGENTS, methods: Sequence[str] = ZOO_METHODS, member: str = "seed0",
              command: str = "") -> dict:
    """Copy from a finished grid (GRID/LAYOUT/results.json) each layout's `methods` (their `member`) and its
    human proxy into `out`, and write the index. Returns the index."""
    layouts = sorted(Path(grid).glob("*/results.json"))
    if not layouts:
        raise ZooError(f"{grid}: no LAYOUT/results.json; build the zoo from a finished `gamma grid --out` folder")
    entries = []
    for results_path in layouts:
        results = json.loads(results_path.read_text())
        layout = results["layout"]
        for method in methods:
            if method not in results["methods"]:
                continue
            run = results["methods"][method]
            index = run_member_index(run, member)
            measured = {partner: round(values[index], 2) for partner, values in run["final"].items()}
            entries.append({**_copy(Path(run["path"]), member, out, layout, method, measured),
                            "preset": results["preset"], "seeds": results["seeds"]})
        proxy = results.get("partner_sources", {}).get(PROXY)
        if proxy:
            entries.append(_copy(Path(proxy["path"]), None, out, layout, PROXY, {}))
    index = {"grid": str(grid), "layouts": [path.parent.name for path in layouts],
             "grid_config": _grid_config(Path(grid)), "command": command,
             "code_version": code_version(), "created": time.strftime("%Y-%m-%dT%H:%M:%S"), "entries": entries}
    atomic_write_bytes(Path(out) / INDEX, json.dumps(index, indent=1).encode())
    return index


def check_states(layout: str, dynamics: str, encoding: str) -> tuple[jax.Array, jax.Array]:
    """A fixed set of states of `layout` (random actions from random start cells and random objects in pots and
    hands, the same every time) as both players' observations [T, E x 2, ...] and episode starts [T, E x 2]."""
    env = Overcooked(layout, dynamics, horizon=CHECK_STEPS, random_start_pos=True, random_object_prob=0.5)
    keys = jax.random.split(jax.random.PRNGKey(0), CHECK_ENVS)
    states = jax.vmap(env.reset)(keys)

    def step(states, key):
        actions = jax.random.randint(key, (CHECK_ENVS, 2), 0, NUM_ACTIONS)
        return jax.vmap(env.step)(jax.random.split(key, CHECK_ENVS), states, actions)[0], states
    _, visited = jax.lax.scan(step, states, jax.random.split(jax.random.PRNGKey(1), CHECK_STEPS))
    obs = jax.vmap(lambda s: observe(env, encoding, s))(visited)        # [T, E, 2, ...]
    first = jnp.zeros(obs.shape[:3], bool).at[0].set(True)
    return obs.reshape(CHECK_STEPS, CHECK_ENVS * 2, *obs.shape[3:]), first.reshape(CHECK_STEPS, -1)


def action_probs(net: NetConfig, params, obs: jax.Array, first: jax.Array) -> np.ndarray:
    """The policy's action distribution [T, N, 6] along the check states (a recurrent net's state carried)."""
    module = PolicyNet(net)

    def step(hidden, inputs):
        o, f = inputs
        hidden, logits, _ = module.apply(params, hidden, o, f)
        return hidden, jax.nn.softmax(logits)
    return np.asarray(jax.lax.scan(step, module.initial_hidden(obs.shape[1]), (obs, first))[1])


def rounding_effect(net: NetConfig, params, rounded, states: tuple[jax.Array, jax.Array]) -> dict:
    """What playing `rounded` (e.g. float16-stored) parameters instead of `params` (one member's) changes on the
    check states: greedy actions that differ, and the largest change of an action's probability."""
    full, low = (action_probs(net, p, *states) for p in (params, rounded))
    was, now = full.argmax(-1), low.argmax(-1)
    margin = np.take_along_axis(full, was[..., None], -1)[..., 0] - np.take_along_axis(full, now[..., None], -1)[..., 0]
    return {"states": int(was.size), "greedy_flips": int((was != now).sum()),
            "greedy_changed": int(((was != now) & (margin > TIE)).sum()),  # flips that are not ties
            "max_prob_change": float(np.abs(full - low).max())}


def half_is_safe(effect: dict) -> bool:
    """No greedy action changes (beyond ties) and no action's probability moves more than HALF_TOLERANCE."""
    return effect["greedy_changed"] == 0 and effect["max_prob_change"] <= HALF_TOLERANCE


def as_float16(params):
    """The parameters as float16 would store them, back in float32 (what a float16 zoo entry plays)."""
    return jax.tree.map(lambda p: jnp.asarray(p, jnp.float16).astype(p.dtype), params)


def run_member_index(run: dict, member: str) -> int:
    members = json.loads((Path(run["path"]) / "evaluation.json").read_text())["members"]
    if member not in members:
        raise ZooError(f"{run['path']}: no member {member!r} (members: {', '.join(members)})")
    return members.index(member)


def _copy(source: Path, member: str | None, out: Path, layout: str, method: str, measured: dict) -> dict:
    pop = load_population(source)
    member = member or pop.members[0].id
    keep = pop.indices(member)
    folder = f"{layout}/{method_slug(method)}"
    params = without_critic(jax.tree.map(lambda p: p[keep], pop.params))
    one = jax.tree.map(lambda p: p[0], params)
    effect = None if "context" in pop.manifest else (  # a z-conditioned input is not an env observation
        rounding_effect(pop.net, one, as_float16(one), check_states(pop.layout, pop.dynamics, pop.net.obs)))
    half = effect is not None and half_is_safe(effect)
    extra = {key: value for key, value in pop.manifest.items() if key not in _POPULATION_KEYS}
    save_population(Path(out) / folder, method=pop.method, layout=pop.layout, dynamics=pop.dynamics,
                    horizon=pop.horizon, net=pop.net, members=[pop.members[int(keep[0])]], params=params,
                    config=pop.manifest["config"], compress=True, half=half,
                    extra={**extra, "zoo": {"from": str(source), "member": member, "critic": "zeroed (plays only)",
                                            "float16_check": effect}})
    size = sum(f.stat().st_size for f in (Path(out) / folder).iterdir())
    return {"name": f"{layout}/{method}", "layout": layout, "method": method, "folder": folder, "member": member,
            "from": str(source), "measured": measured, "bytes": size, "stored_as": "float16" if half else "float32",
            **({"val_accuracy": pop.manifest["bc"]["val_accuracy"]} if "bc" in pop.manifest else {})}


def _grid_config(grid: Path) -> dict | None:
    """The configuration in GRID/grid.json, written by the last `gamma grid` on this folder: its `layouts` are
    those that command named (the index's own `layouts` are those the zoo was built from)."""
    path = grid / "grid.json"
    return json.loads(path.read_text())["config"] if path.exists() else None

"""Building the zoo from a finished grid (`gamma zoo build`): copy each layout's Cooperators (one seed each) and its
human proxy, stored as float16 where that changes no action of a fixed set of states, and measure each Cooperator
again with its shipped parameters."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gamma_coop.artifacts import atomic_write_bytes, code_version, method_slug
from gamma_coop.nets.policy import NetConfig, PolicyNet, without_critic
from gamma_coop.overcooked import NUM_ACTIONS, Overcooked, observe
from gamma_coop.partners.population import load_population, save_population
from gamma_coop.zoo import AGENTS, INDEX, PROXY, ZooError, zoo_builds, zoo_index

_POPULATION_KEYS = {"format", "method", "layout", "dynamics", "horizon", "net", "members", "config",
                    "code_version", "created", "stored_as"}


HALF_TOLERANCE = 0.01  # the most float16 storage may move any action's probability on the check states
TIE = 1e-3  # a greedy action that flips between two actions this close in probability is a tie, not a change
CHECK_ENVS, CHECK_STEPS = 16, 25  # the check states: random play from random starts and objects, fixed seed


def build_zoo(grid: Path, out: Path = AGENTS, methods: Optional[Sequence[str]] = None, member: str = "seed0",
              command: str = "", layouts: Optional[Sequence[str]] = None) -> dict:
    """Copy from a finished grid (GRID/LAYOUT/results.json) each layout's Cooperators of `methods` (default: every
    method it trained; their `member`) and its human proxy into `out`, and write the index. Each Cooperator's
    returns are measured again with the parameters as shipped (float16 where that is safe), against the
    evaluation partners of its grid run, with that run's episodes and seed; the grid's own figure for that seed
    stays beside them (`grid_measured`). `layouts`: only these finished layouts (default: every one). Layouts
    already in `out` that this build does not take keep their agents and their build record, so a zoo can be
    built layout by layout from grids that ran on different days or machines. Returns the index."""
    finished = {path.parent.name: path for path in sorted(Path(grid).glob("*/results.json"))}
    if not finished:
        raise ZooError(f"{grid}: no LAYOUT/results.json; build the zoo from a finished `gamma grid --out` folder")
    if unknown := [layout for layout in (layouts or []) if layout not in finished]:
        raise ZooError(f"{grid}: no finished grid run for {', '.join(unknown)} (finished: {', '.join(finished)})")
    taken = sorted(layouts or finished)
    staging = Path(out) / ".building"  # the new layouts' agents, moved in only when all are built and measured
    shutil.rmtree(staging, ignore_errors=True)
    entries = []
    for layout in taken:
        results = json.loads(finished[layout].read_text())
        for method in (results["methods"] if methods is None else [m for m in methods if m in results["methods"]]):
            run = results["methods"][method]
            index = run_member_index(run, member)
            entry = _copy(Path(run["path"]), member, staging, layout, method)
            entry["measured"] = remeasured(finished[layout].parent, method, staging / entry["folder"])
            entry["grid_measured"] = {partner: round(values[index], 2) for partner, values in run["final"].items()}
            entries.append({**entry, "preset": results["preset"], "seeds": results["seeds"],
                            **({"exploits_proxy": True} if run.get("exploits_proxy") else {})})
        proxy = results.get("partner_sources", {}).get(PROXY)
        if proxy:
            entries.append({**_copy(Path(proxy["path"]), None, staging, layout, PROXY), "measured": {}})
    build = {"grid": str(grid), "layouts": taken, "grid_config": _grid_config(Path(grid)), "command": command,
             "code_version": code_version(), "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
    previous = zoo_index(out)
    kept = [e for e in previous["entries"] if e["layout"] not in taken]
    builds = [{**b, "layouts": [layout for layout in b["layouts"] if layout not in taken]}
              for b in zoo_builds(previous)]
    all_entries = kept + entries
    index = {"layouts": sorted({e["layout"] for e in all_entries}),
             "builds": [b for b in builds if b["layouts"]] + [build], "entries": all_entries}
    for layout in taken:  # each rebuilt layout replaced whole, so no agent of an earlier build stays behind
        shutil.rmtree(Path(out) / layout, ignore_errors=True)
        if (staging / layout).exists():
            (staging / layout).rename(Path(out) / layout)
    shutil.rmtree(staging, ignore_errors=True)
    atomic_write_bytes(Path(out) / INDEX, json.dumps(index, indent=1).encode())
    return index


def remeasured(run_dir: Path, method: str, agent: Path) -> dict:
    """The mean return of the zoo agent in `agent` with each evaluation partner of its run (RUN/stages'
    evaluation record: the partners, episodes and seed the run's evaluation used)."""
    from gamma_coop.evaluation.cooperators import evaluate_cooperator
    record = run_dir / "stages" / f"evaluation-{method_slug(method)}.json"
    if not record.exists():
        raise ZooError(f"{record}: no evaluation record to measure {method} again with; build the zoo from a "
                       f"finished grid")
    config = json.loads(record.read_text())["config"]
    partners = {name: load_population(Path(folder)).agent(which) for name, (folder, which) in
                config["evaluators"].items()}
    result = evaluate_cooperator(agent, partners, episodes=config["episodes"], curve_episodes=config["curve_episodes"],
                                 seed=config["seed"])
    return {partner: round(values[0], 2) for partner, values in result["final"].items()}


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


def _copy(source: Path, member: str | None, out: Path, layout: str, method: str) -> dict:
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
    trained_by = pop.manifest.get("code_version")  # the copy's own code_version is the build's
    save_population(Path(out) / folder, method=pop.method, layout=pop.layout, dynamics=pop.dynamics,
                    horizon=pop.horizon, net=pop.net, members=[pop.members[int(keep[0])]], params=params,
                    config=pop.manifest["config"], compress=True, half=half,
                    extra={**extra, "zoo": {"from": str(source), "member": member, "critic": "zeroed (plays only)",
                                            "float16_check": effect, "trained_by": trained_by}})
    size = sum(f.stat().st_size for f in (Path(out) / folder).iterdir())
    return {"name": f"{layout}/{method}", "layout": layout, "method": method, "folder": folder, "member": member,
            "from": str(source), "trained_by": trained_by, "bytes": size, "stored_as": "float16" if half else "float32",
            **({"val_accuracy": pop.manifest["bc"]["val_accuracy"]} if "bc" in pop.manifest else {})}


def _grid_config(grid: Path) -> dict | None:
    """The configuration in GRID/grid.json, written by the last `gamma grid` on this folder: its `layouts` are
    those that command named (the index's own `layouts` are those the zoo was built from)."""
    path = grid / "grid.json"
    return json.loads(path.read_text())["config"] if path.exists() else None

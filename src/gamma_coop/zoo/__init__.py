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

from gamma_coop.artifacts import atomic_write_bytes, code_version
from gamma_coop.nets.policy import without_critic
from gamma_coop.partners.population import load_population, save_population

AGENTS = Path(__file__).parent / "agents"
INDEX = "index.json"
ZOO_METHODS = ("FCP+GAMMA", "GAMMA-HA-DFT")   # the Cooperators shipped; the proxy comes with each human layout
PROXY = "bc_test"
_POPULATION_KEYS = {"format", "method", "layout", "dynamics", "horizon", "net", "members", "config",
                    "code_version", "created"}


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


def run_member_index(run: dict, member: str) -> int:
    members = json.loads((Path(run["path"]) / "evaluation.json").read_text())["members"]
    if member not in members:
        raise ZooError(f"{run['path']}: no member {member!r} (members: {', '.join(members)})")
    return members.index(member)


def _copy(source: Path, member: str | None, out: Path, layout: str, method: str, measured: dict) -> dict:
    pop = load_population(source)
    member = member or pop.members[0].id
    keep = pop.indices(member)
    folder = f"{layout}/{method.lower().replace('+', '-')}"
    params = without_critic(jax.tree.map(lambda p: p[keep], pop.params))
    extra = {key: value for key, value in pop.manifest.items() if key not in _POPULATION_KEYS}
    save_population(Path(out) / folder, method=pop.method, layout=pop.layout, dynamics=pop.dynamics,
                    horizon=pop.horizon, net=pop.net, members=[pop.members[int(keep[0])]], params=params,
                    config=pop.manifest["config"], compress=True,
                    extra={**extra, "zoo": {"from": str(source), "member": member, "critic": "zeroed (plays only)"}})
    size = sum(f.stat().st_size for f in (Path(out) / folder).iterdir())
    return {"name": f"{layout}/{method}", "layout": layout, "method": method, "folder": folder, "member": member,
            "from": str(source), "measured": measured, "bytes": size,
            **({"val_accuracy": pop.manifest["bc"]["val_accuracy"]} if "bc" in pop.manifest else {})}


def _grid_config(grid: Path) -> dict | None:
    """The configuration in GRID/grid.json, written by the last `gamma grid` on this folder: its `layouts` are
    those that command named (the index's own `layouts` are those the zoo was built from)."""
    path = grid / "grid.json"
    return json.loads(path.read_text())["config"] if path.exists() else None

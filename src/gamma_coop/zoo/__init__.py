"""The zoo: trained agents shipped inside the package, so that a fresh install can play and run a study without
training anything.

    gamma zoo list                                   what ships, and the returns measured for it
    gamma play --agent zoo:counter_circuit_o_1order/FCP+GAMMA
    source = "zoo:cramped_room/bc_test"              (an agent of a study config)

Each entry is a one-member population (`gamma_coop.partners.population`) taken from a finished `gamma grid`
run: seed 0 of each Cooperator the grid trained, or the human proxy (`bc_test`, BC on the 2019 test split). Its
critic is zeroed (actions never read it; see `nets.policy.without_critic`) and its file compressed, so the zoo
stays small.
Building one (`zoo.build`, above the evaluation layer: it measures each agent again) is `gamma zoo build`.
`agents/index.json` lists the entries, each Cooperator's returns against its run's evaluation partners measured
again with the parameters as shipped (and the grid's own figures for that seed beside them), and the builds that
made them: per build its layouts, the grid's configuration, the command and the code version. A build replaces
the layouts it takes and keeps the others, so the zoo can grow layout by layout.
"""

from __future__ import annotations

import json
from pathlib import Path

AGENTS = Path(__file__).parent / "agents"
INDEX = "index.json"
PROXY = "bc_test"


class ZooError(ValueError):
    """A zoo name that does not ship, or a grid the zoo cannot be built from."""


def zoo_index(root: Path = AGENTS) -> dict:
    path = Path(root) / INDEX
    return json.loads(path.read_text()) if path.exists() else {"entries": []}


def zoo_builds(index: dict) -> list[dict]:
    """The builds an index was made by, each with the layouts it holds (grid, command, code version, date). An
    index from before layout-by-layout builds names one build at its top level."""
    if "builds" in index:
        return index["builds"]
    keys = ("grid", "layouts", "grid_config", "command", "code_version", "created")
    return [{key: index.get(key) for key in keys}] if index.get("entries") else []


def zoo_path(name: str, root: Path = AGENTS) -> Path:
    """The artifact folder of a zoo entry, LAYOUT/METHOD (e.g. cramped_room/FCP+GAMMA)."""
    entries = {e["name"]: e for e in zoo_index(root)["entries"]}
    if name not in entries:
        raise ZooError(f"{name!r} does not ship; the zoo has {', '.join(entries) or 'no agents'} (gamma zoo list)")
    return Path(root) / entries[name]["folder"]

"""`gamma eval`: pair two agents (both seats), or a population's cross-play matrix."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from gamma_coop.cli.common import (SEED, WRITABLE_FILE, WRITABLE_FOLDER, agent, console, fail, game, population,
                                   working)

app = typer.Typer(help="Evaluate agents: a pair (both seats), or a population's cross-play matrix.")


@app.callback(invoke_without_command=True)
def eval_pair(ctx: typer.Context,
              a: Optional[str] = typer.Option(None, help="population dir, DIR:MEMBER_ID or zoo:LAYOUT/METHOD"),
              b: Optional[str] = typer.Option(None, help="population dir, DIR:MEMBER_ID or zoo:LAYOUT/METHOD"),
              episodes: int = typer.Option(50, min=2, help="episodes per seat order"),
              gif: Optional[Path] = typer.Option(None, help="also write a GIF of one episode (a in seat 0)",
                                                callback=WRITABLE_FILE),
              seed: int = SEED):
    """Pair agent A with agent B in both seat orders: mean +- standard error of the sparse return."""
    if ctx.invoked_subcommand is not None:
        return
    if a is None or b is None:
        fail("give --a and --b (population dirs, DIR:MEMBER_ID or zoo:LAYOUT/METHOD), or a subcommand: "
             "gamma eval crossplay DIR")
    import jax

    from gamma_coop.partners.rollout import episode_gif, evaluate_pair
    agent_a, ia = agent(a)
    agent_b, ib = agent(b)
    if agent_a.layout != agent_b.layout or agent_a.dynamics != agent_b.dynamics:
        fail(f"the agents were trained on different games: {agent_a.layout}/{agent_a.dynamics} vs "
             f"{agent_b.layout}/{agent_b.dynamics}")
    env = game(agent_a.layout, agent_a.dynamics, agent_a.horizon)
    name_a, name_b = (f"{x.population.path}:{x.identities[i]}" for x, i in ((agent_a, ia), (agent_b, ib)))
    with working(f"playing {2 * episodes} episodes on {env.layout.name}"):
        result = evaluate_pair(env, agent_a, agent_b, episodes, jax.random.PRNGKey(seed), ia, ib)
    console.print(f"{name_a} + {name_b} on {env.layout.name}: {result.mean:.1f} +- {result.se:.1f} "
                  f"(a in seat 0: {result.by_seat[0]:.1f}, seat 1: {result.by_seat[1]:.1f}; "
                  f"{2 * episodes} episodes)")
    if gif:
        with working(f"rendering {gif}"):
            ret = episode_gif(env, agent_a, agent_b, ia, ib, gif, jax.random.PRNGKey(seed + 1))
        console.print(f"wrote {gif}: one episode, return {ret:.0f}")


@app.command("crossplay")
def eval_crossplay(population_dir: Path = typer.Argument(..., metavar="POPULATION", help="population directory"),
                   episodes: int = typer.Option(8, min=2, help="episodes per ordered pair"),
                   out: Optional[Path] = typer.Option(None, help="folder for crossplay.png / .json",
                                                      show_default="the population directory",
                                                      callback=WRITABLE_FOLDER),
                   seed: int = SEED):
    """Every ordered pair of members: the cross-play matrix as a table, a heat-map PNG and JSON."""
    import numpy as np

    from gamma_coop.evaluation.crossplay import population_crossplay
    pop = population(str(population_dir))
    m = len(pop.members)
    with working(f"cross-play of {m} members ({m * m * episodes} episodes)"):
        r = population_crossplay(pop, episodes, seed, out or pop.path)
    table = Table("seat 0 \\ seat 1", *r["members"], title=f"cross-play, {pop.method} on {pop.layout} "
                  f"(mean sparse return, {episodes} episodes per pair; * held out)")
    for label, row in zip(r["members"], r["mean"]):
        table.add_row(label, *[f"{x:.0f}" for x in row])
    console.print(table)
    console.print(f"cross-play gap of the final members (1 - cross-play / self-play): {r['crossplay_gap_final']:.2f}")
    share = np.array([np.nan if x is None else x for x in r["tomato_share"]])
    if np.nanmax(np.nan_to_num(share, nan=0.0)) > 0:
        kinds = ["tomato" if x > 0.5 else "onion" for x in np.nan_to_num(share, nan=0.0)]
        console.print("soup per member (self-play pottings): "
                      + ", ".join(f"{label}={k}" for label, k in zip(r["members"], kinds)))
    console.print(f"wrote {r['png']} and {r['json']}")

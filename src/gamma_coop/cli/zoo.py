"""`gamma zoo`: the trained agents shipped with the package (list them; build a zoo from a finished grid)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.table import Table

from gamma_coop.cli.common import WRITABLE_FOLDER, console, fail

app = typer.Typer(help="Trained agents shipped with the package: zoo:LAYOUT/METHOD wherever an agent is named.")


@app.command("list")
def zoo_list():
    """What ships, layout by layout: each agent with the returns measured for it."""
    from gamma_coop.zoo import PROXY, zoo_builds, zoo_index
    index = zoo_index()
    if not index["entries"]:
        fail("this installation ships no zoo agents")
    partners = sorted({p for e in index["entries"] for p in e["measured"]}, key=lambda p: (p != "bc_test", p))
    table = Table("agent", "member", *[f"vs {p}" for p in partners], "size", title="gamma zoo, by layout (mean "
                  "sparse return over its grid run's evaluation episodes)")
    layout = None
    for e in sorted(index["entries"], key=lambda e: e["layout"]):  # each layout's entries in the order built
        if layout is not None and e["layout"] != layout:
            table.add_section()
        layout = e["layout"]
        measured = [f"{e['measured'][p]:.1f}" if p in e["measured"] else "-" for p in partners]
        if e["method"] == "bc_test":
            measured[0] = f"(proxy; action accuracy {e['val_accuracy']:.2f})" if "val_accuracy" in e else "(proxy)"
        elif e.get("exploits_proxy") and PROXY in e["measured"]:
            measured[0] += " †"
        table.add_row(f"zoo:{e['name']}", e["member"], *measured, f"{e['bytes'] / 1024:.0f} KB")
    console.print(table)
    if any(e.get("exploits_proxy") for e in index["entries"]):
        console.print(f"† trained with a BC model of humans: not judged with the human proxy {PROXY} (the paper's "
                      f"protocol)")
    for build in zoo_builds(index):
        built = [e for e in index["entries"] if e["layout"] in build["layouts"]]
        trained = sorted({e["trained_by"] for e in built if e.get("trained_by")})
        how = ("measured again with the shipped parameters" if all("grid_measured" in e for e in built if e["measured"])
               else "as its grid run measured that seed")  # a build from before agents were measured again
        console.print(f"{', '.join(build['layouts'])}: made by {build['command']} (code {build['code_version']}, "
                      f"{build['created']})" + (f"; trained by code {', '.join(trained)}" if trained else "")
                      + f"; returns {how}")


@app.command("build")
def zoo_build(grid: Path = typer.Option(..., help="a `gamma grid --out` folder (its finished layouts are taken)"),
              out: Path = typer.Option(None, help="zoo folder", show_default="the package's zoo",
                                       callback=WRITABLE_FOLDER),
              member: str = typer.Option("seed0", help="which seed of each Cooperator"),
              layouts: str = typer.Option("", help="comma-separated finished layouts to take",
                                          show_default="every finished layout")):
    """Copy each finished layout's Cooperators (one seed of every method) and its human proxy, and measure each
    Cooperator again as shipped. The zoo's other layouts keep their agents: it can grow layout by layout."""
    from gamma_coop.zoo import AGENTS, ZooError
    from gamma_coop.zoo.build import build_zoo
    try:
        index = build_zoo(grid, out or AGENTS, member=member, command="gamma zoo " + " ".join(sys.argv[2:]),
                          layouts=[name for name in layouts.split(",") if name] or None)
    except ZooError as err:
        fail(str(err))
    total = sum(e["bytes"] for e in index["entries"])
    console.print(f"{len(index['entries'])} agents on {len(index['layouts'])} layouts ({', '.join(index['layouts'])}), "
                  f"{total / 1024:.0f} KB, in {out or AGENTS}; built now: {', '.join(index['builds'][-1]['layouts'])}")

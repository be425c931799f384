"""`gamma study serve | export | report`, `gamma play` and `gamma bench study`. The web stack (the `study`
extra) is imported only inside the commands, so `gamma --help` works without it."""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import tempfile
import time
import webbrowser
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from gamma_coop.cli.common import console, err_console, fail  # one error line, markup escaped

study_app = typer.Typer(help="The human study: serve it, export its games, report its results.",
                        no_args_is_help=True, pretty_exceptions_enable=False)
ADMIN_TOKEN_ENV = "GAMMA_STUDY_ADMIN_TOKEN"


def _need_study_extra() -> None:
    try:
        import fastapi, sqlalchemy, uvicorn  # noqa: F401
    except ImportError as err:
        fail(f"the study needs its extra packages ({err.name} is missing): pip install 'gamma-coop[study]'")


def _config(path: Path):
    _need_study_extra()
    from gamma_coop.study.config import StudyConfigError, load_config
    try:
        return load_config(path)
    except StudyConfigError as err:
        fail(str(err))


def _database(config: Optional[Path], db: Optional[str]):
    """The study database, named by the config (its [study].database) or directly by --db URL."""
    if (config is None) == (db is None):
        fail("give either --config STUDY.toml or --db URL")
    url = _config(config).database_url if config else db
    if url.startswith("sqlite:///") and not Path(url.removeprefix("sqlite:///")).is_file():
        fail(f"{url}: no such database (has the study been served yet?)")
    from gamma_coop.study.storage import Database, DatabaseUnusable
    try:
        return Database(url)
    except DatabaseUnusable as err:
        fail(str(err))


def _runtime(config, token: Optional[str] = None):
    """The server's runtime for a config, or one error line when its database cannot be used."""
    from gamma_coop.study.server import Runtime
    from gamma_coop.study.storage import DatabaseUnusable
    try:
        return Runtime(config, token)
    except DatabaseUnusable as err:
        fail(str(err))


def _prepare(runtime) -> None:
    from gamma_coop.study.agents import AgentSourceError
    with err_console.status("preparing") as status:
        try:
            runtime.prepare(progress=lambda message: status.update(message))
        except (AgentSourceError, ValueError) as err:
            fail(str(err))
    if runtime.interrupted_games:
        err_console.print(f"[yellow]{runtime.interrupted_games} games left running by an earlier server are now "
                          f"marked incomplete[/]")


def _without_client_tracebacks(record: logging.LogRecord) -> bool:
    """uvicorn logs a client's invalid UTF-8 text frame with its own traceback, then closes the socket with 1007:
    kept as its one line, so a client cannot write tracebacks into the log."""
    if record.getMessage().startswith("Invalid UTF-8"):
        record.exc_info, record.exc_text = None, None
    return True


def _serve(runtime, host: str, port: int, status_every: float, on_ready=lambda: None) -> None:
    """Run the app until Ctrl-C, printing a status line every `status_every` seconds and a summary at the end."""
    import uvicorn

    from gamma_coop.study.frontdoor import uvicorn_config
    from gamma_coop.study.server import create_app
    app = create_app(runtime)
    # What is loaded by now (JAX, the compiled agents, the app) lives as long as the server: frozen out of the
    # collector's sight, a full collection scans only what the games allocate (otherwise a pause of many ms)
    gc.collect()
    gc.freeze()
    # the front door's limits (study.frontdoor); state messages are a few hundred bytes: compressing each for every
    # client costs the loop more than it saves; frequent pings find a socket whose network is gone (no close)
    server = uvicorn.Server(uvicorn_config(app, host, port, runtime.config.study))
    logging.getLogger("uvicorn.error").addFilter(_without_client_tracebacks)
    started = time.monotonic()

    async def main():
        async def status():
            while status_every > 0:
                await asyncio.sleep(status_every)
                err_console.print(f"[dim]{time.strftime('%H:%M:%S')}[/] {runtime.status_line()}")

        task = asyncio.create_task(status())
        on_ready()
        try:
            await server.serve()
        finally:
            task.cancel()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:  # uvicorn re-raises the Ctrl-C it handled, once it has shut down cleanly
        pass
    err_console.print(f"[bold]stopped after {time.monotonic() - started:.0f} s[/]: {runtime.status_line()}")


@study_app.command("serve")
def serve(config: Path = typer.Option(..., help="the study's TOML config"),
          host: str = typer.Option("127.0.0.1", help="address to listen on"),
          port: int = typer.Option(8000, min=1, max=65535, help="port to listen on"),
          status_every: float = typer.Option(30.0, help="seconds between status lines (0: none)")):
    """Serve the study: participants start at /join (or an admin invite link); admins at /admin."""
    cfg = _config(config)
    token = os.environ.get(ADMIN_TOKEN_ENV)
    runtime = _runtime(cfg, token)
    _prepare(runtime)
    base = f"http://{host}:{port}"
    err_console.print(f"[bold]{cfg.study.title}[/]: {len(cfg.agents)} agents, rounds on "
                      f"{', '.join(cfg.rounds.layouts)}, tick {cfg.study.tick_ms} ms, database {cfg.database_url}")
    err_console.print(f"participants: {base}/join    admin: {base}/admin  (token "
                      + (f"from ${ADMIN_TOKEN_ENV})" if token else f"{runtime.admin_token}; set ${ADMIN_TOKEN_ENV} "
                         f"to choose it)"))
    _serve(runtime, host, port, status_every)


@study_app.command("export")
def export(out: Path = typer.Option(..., help="trajectory file (.npz) to write"),
           config: Optional[Path] = typer.Option(None, help="the study's config (names its database)"),
           db: Optional[str] = typer.Option(None, help="or the database's SQLAlchemy URL"),
           practice: bool = typer.Option(False, "--practice", help="also export practice games"),
           incomplete: bool = typer.Option(False, "--incomplete", help="also export games that were cut off"),
           attentive_only: bool = typer.Option(False, "--attentive-only",
                                               help="leave out participants who failed the attention check")):
    """Export games to the trajectory store, for BC training and `gamma vae finetune --human-data FILE`."""
    _need_study_extra()
    from rich.progress import Progress

    from gamma_coop.study.export import NoGamesError, check_replay, export_games
    database = _database(config, db)
    try:
        with Progress(console=err_console, transient=True) as progress:
            task = progress.add_task("exporting games", total=None)
            export = export_games(database, out, practice, incomplete, attentive_only,
                                  progress=lambda d, t: progress.update(task, completed=d, total=t))
    except NoGamesError as err:
        fail(str(err))
    except OSError as err:
        fail(f"{out}: cannot be written ({err.strerror or err})")
    for line in export.damaged:
        err_console.print(f"[yellow]left out:[/] {escape(line)}")
    path, games = export.path, export.games
    problems = check_replay(path)
    for line in problems[:5]:
        err_console.print(f"[yellow]mismatch:[/] {line}")
    console.print(f"wrote {path}: {games} games, {export.steps} steps ({export.absent_steps} of them a player's absent, "
                  f"left out of learning); replayed through the env: {games - len(problems)}/{games} reproduce their "
                  f"recorded rewards" + (f"; {len(export.damaged)} damaged games left out" if export.damaged else ""))
    if problems:
        raise typer.Exit(1)


@study_app.command("report")
def report(out: Path = typer.Option(Path("study_report"), help="folder for report.md and its PNGs"),
           config: Optional[Path] = typer.Option(None, help="the study's config (names its database)"),
           db: Optional[str] = typer.Option(None, help="or the database's SQLAlchemy URL"),
           all_participants: bool = typer.Option(False, "--all-participants",
                                                 help="keep participants who failed the attention check")):
    """Scores per agent (mean +- SE), Welch t-tests with Holm-Bonferroni, Likert plots: report.md + PNGs."""
    _need_study_extra()
    from gamma_coop.study.report import build_report, write_report
    database = _database(config, db)
    title = _config(config).study.title if config else "Study"
    with err_console.status("computing the report"):
        result = build_report(database, attentive_only=not all_participants)
        try:
            path = write_report(result, out, title)
        except OSError as err:
            fail(f"{out}: cannot be written ({err.strerror or err})")
    table = Table("layout", "agent", "rounds", "score (mean +- SE)", title="team score per agent")
    for r in result.scores:
        table.add_row(r.layout, r.agent, str(r.n), f"{r.mean:.1f} +- {r.se:.1f}")
    console.print(table)
    significant = sum(c.p_holm < 0.05 for c in result.comparisons)
    console.print(f"wrote {path} ({len(result.comparisons)} comparisons, {significant} significant after Holm; "
                  f"{len(result.likert)} rating plots); {result.participants} participants, "
                  f"{result.excluded} left out")


PLAY_ROOTS = ["."]  # gamma play takes agents from under the current folder (and the zoo)


def play(agent: str = typer.Option("scripted:random", help="agent source, e.g. zoo:cramped_room/FCP+GAMMA, "
                                   "population:runs/fcp:s0-final, scripted:random, scripted:stay"),
         layout: Optional[str] = typer.Option(None, help="layout name",
                                              show_default="the agent's, else cramped_room"),
         host: str = typer.Option("127.0.0.1", help="address to listen on"),
         port: int = typer.Option(8000, min=1, max=65535, help="port to listen on"),
         tick_ms: int = typer.Option(150, help="milliseconds per step"),
         horizon: int = typer.Option(400, help="steps in the game"),
         open_browser: bool = typer.Option(True, "--open/--no-open", help="open the game in the browser"),
         db: Optional[Path] = typer.Option(None, help="SQLite file to keep the game in",
                                           show_default="a temporary one")):
    """Play one game in the browser with an agent (a local study of one round; Ctrl-C to stop)."""
    _need_study_extra()
    from gamma_coop.study.config import StudyConfigError, parse_config
    checked = {}
    if layout is None:  # the agent's own game: read it after the same checks the study makes (agent roots)
        from gamma_coop.sources import SourceError
        from gamma_coop.study.agents import AgentSourceError, check_source
        try:  # its manifest, not the agent: the study loads it once
            checked["agent"] = check_source(agent, Path.cwd(), [(Path.cwd() / root).resolve() for root in PLAY_ROOTS])
            layout = checked["agent"].trained_on() or "cramped_room"
        except AgentSourceError as err:
            fail(str(err))
        except SourceError as err:
            fail(str(AgentSourceError.of(err)))
    database = db.resolve() if db else Path(tempfile.mkdtemp(prefix="gamma-play-")) / "play.db"
    data = {"study": {"title": "gamma play", "database": f"sqlite:///{database}", "tick_ms": tick_ms,
                      "horizon": horizon, "agent_roots": PLAY_ROOTS},
            "agents": [{"name": "agent", "source": agent}], "rounds": {"layouts": [layout], "survey": False}}
    try:
        config = parse_config(data, Path.cwd(), "gamma play", checked)
    except StudyConfigError as err:
        fail(str(err))
    runtime = _runtime(config)
    _prepare(runtime)
    url = f"http://{host}:{port}/s/{runtime.enroll('local').token}"
    console.print(f"play {agent} on {layout}: [bold]{url}[/]  (the game is kept in {database}; Ctrl-C to stop)")
    _serve(runtime, host, port, status_every=0, on_ready=(lambda: webbrowser.open(url)) if open_browser else
           (lambda: None))


def bench_study(games: int = typer.Option(20, min=1, help="concurrent scripted participants"),
                layout: str = typer.Option("cramped_room", help="layout name"),
                tick_ms: int = typer.Option(150, help="target tick, milliseconds"),
                horizon: int = typer.Option(400, help="steps per game"),
                agent: str = typer.Option("untrained", help="'untrained' (the paper's CNN + GRU at its random "
                                          "initialisation) or an agent source"),
                hostile: bool = typer.Option(False, "--hostile", help="one hostile client beside the games: "
                                             "endless 100 MB chunked bodies, a flood on 6 websockets, 1 MB headers, "
                                             "100 never-finished headers, bursts of 600 connections")):
    """Concurrent scripted participants over loopback: tick interval p50/p99 against the target, lost steps."""
    _need_study_extra()
    from gamma_coop.study.bench import run_bench
    with err_console.status("benchmark") as status:
        try:
            r = run_bench(games, layout, tick_ms, horizon, agent, hostile=hostile,
                          progress=lambda message: status.update(message))
        except (RuntimeError, ValueError) as err:  # ValueError: e.g. an unknown layout
            fail(str(err))
    table = Table("measure", "value", "target", title=f"study load: {games} games x {horizon} steps on {layout} "
                  f"({r.wall_s:.0f} s)")
    table.add_row("tick interval p50 (server)", f"{r.tick_p50_ms:.1f} ms", f"{tick_ms} ms")
    table.add_row("tick interval p99 (server)", f"{r.tick_p99_ms:.1f} ms", f"{tick_ms} ms")
    table.add_row("tick interval max (server)", f"{r.tick_max_ms:.1f} ms", "")
    table.add_row("state arrival p50 / p99 (clients)", f"{r.client_p50_ms:.1f} / {r.client_p99_ms:.1f} ms",
                  f"{tick_ms} ms")
    table.add_row("games complete", f"{r.complete}/{r.games}", f"{r.games}")
    table.add_row("steps recorded / lost", f"{r.steps_recorded} / {r.lost_steps}", "0 lost")
    table.add_row("agent late steps (STAY)", str(r.agent_late_steps), "0")
    table.add_row("errors sent to clients", str(r.client_errors), "0")
    if r.hostile:
        h = r.hostile
        table.add_row("hostile: chunked 100 MB bodies cut off", f"{h['posts_cut_off']}/{h['posts']}", "all")
        table.add_row("hostile: flood sockets closed / refused", f"{h['sockets_closed']} / {h['sockets_refused']} "
                      f"of {h['sockets_opened'] + h['sockets_refused']} tries ({h['messages']:,} messages)", "")
        table.add_row("hostile: 1 MB headers refused", f"{h['huge_headers_refused']}/{h['huge_headers']}", "all")
        table.add_row("hostile: never-finished headers closed", f"{h['slow_headers_closed']} of {h['slow_headers']}",
                      "after the header timeout")
        table.add_row("hostile: flood connections closed on arrival",
                      f"{h['flood_closed_on_arrival']} of {h['flood_connections']}", "those past the limit")
    console.print(table)
    console.print(f"load average before {r.load_before[0]:.2f}, after {r.load_after[0]:.2f}; busiest processes: "
                  + "; ".join(r.other_processes))


if __name__ == "__main__":  # `python -m gamma_coop.study.cli serve ...` (what the tests and the benchmark run)
    study_app()

"""The `gamma` command: the root app and its groups, one module each (data, train, eval, vae, bench, run; the
study's own group lives in gamma_coop.study.cli). Each command parses its arguments, calls one library function
and prints; the library is imported inside the commands, so `gamma --help` stays fast."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Optional

import typer

from gamma_coop.cli import bench, data, evaluate, run, train, vae, zoo
from gamma_coop.cli.examples import add_examples
from gamma_coop.study.cli import bench_study, play, study_app  # imports only typer and rich

app = typer.Typer(help="GAMMA: learning to cooperate with humans using generative agents.", no_args_is_help=True,
                  pretty_exceptions_enable=False)
for module in (data, run):
    module.register(app)
app.add_typer(data.app, name="data")
app.add_typer(train.app, name="train")
app.add_typer(evaluate.app, name="eval")
app.add_typer(vae.app, name="vae")
app.add_typer(bench.app, name="bench")
app.add_typer(study_app, name="study")
app.add_typer(zoo.app, name="zoo")
app.command("play")(play)
bench.app.command("study")(bench_study)
add_examples(app)


def compilation_cache_dir(environ) -> Optional[Path]:
    """Where `gamma` keeps compiled XLA programs between runs; None when JAX's own variables decide (a directory
    in JAX_COMPILATION_CACHE_DIR, or JAX_ENABLE_COMPILATION_CACHE=false to compile afresh every time)."""
    if "JAX_COMPILATION_CACHE_DIR" in environ or environ.get("JAX_ENABLE_COMPILATION_CACHE", "").lower() in (
            "0", "false"):
        return None
    return Path(environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gamma-coop" / "xla"


HOST_DEVICES = "--xla_force_host_platform_device_count"


def host_device_flags(environ) -> Optional[str]:
    """XLA_FLAGS with the GAMMA_HOST_DEVICES XLA:CPU host devices the environment asks for, over which training splits
    its vmapped runs (`rl.loop.over_devices`); None when it asks for one (the default) or XLA_FLAGS already sets
    the count. A GPU's programs are not affected."""
    flags, devices = environ.get("XLA_FLAGS", ""), environ.get("GAMMA_HOST_DEVICES", "1")
    if not devices.isdigit() or int(devices) < 1:
        raise typer.BadParameter(f"GAMMA_HOST_DEVICES must be a positive whole number, not {devices!r}")
    if HOST_DEVICES in flags or int(devices) == 1:
        return None
    return f"{flags} {HOST_DEVICES}={devices}".strip()


def _interrupted(signum, frame):
    # Ctrl-C: say what happened and what was kept before the usual exit (checkpoints are written atomically)
    from gamma_coop.cli.common import err_console
    from gamma_coop.training import STOP
    STOP.set()  # in case the KeyboardInterrupt below is lost (`training.STOP`)
    err_console.print("\n[yellow]interrupted[/]: finished stages and checkpoints are kept; run the same command "
                      "with --resume to continue where it stopped")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    raise KeyboardInterrupt


@app.callback()
def _set_up_jax(ctx: typer.Context):
    # Set in the environment, before anything here imports JAX: JAX reads the cache's directory when it is imported,
    # XLA its flags when it starts its backend. Commands that never use JAX do not import it.
    # Every command compiles its rollouts and trainers again on each run (tens of seconds here). XLA's persistent
    # cache keys on the program, so results are unchanged. Not for benchmarks: they report compile times.
    path = compilation_cache_dir(os.environ)
    if path is not None and ctx.invoked_subcommand != "bench":
        os.environ["JAX_COMPILATION_CACHE_DIR"] = str(path)
        # Every program, not only those that took JAX's default 1 s to compile: a stage's hundreds of small ones then
        # load too, and a second base seed compiles in 0.20x of the first's time, not 0.36x (docs/profile.md).
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    # Host devices asked for, benchmarks included: `gamma bench cooperator` splits its runs as stages do.
    if (flags := host_device_flags(os.environ)) is not None:
        os.environ["XLA_FLAGS"] = flags
    if ctx.invoked_subcommand in ("run", "grid", "train", "data", "vae"):  # the commands that can resume
        from gamma_coop.training import STOP  # imports JAX
        STOP.clear()
        previous = signal.signal(signal.SIGINT, _interrupted)
        ctx.call_on_close(lambda: signal.signal(signal.SIGINT, previous))

"""The training and evaluation commands: wrong arguments get one clear message."""

import os

from typer.testing import CliRunner

from gamma_coop.cli import app, compilation_cache_dir

runner = CliRunner()


def _err(result):
    return result.output + (result.stderr if hasattr(result, "stderr") else "")


def test_bad_preset_and_layout_are_refused(tmp_path):
    r = runner.invoke(app, ["train", "selfplay", "--preset", "huge", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--preset must be one of quick, cpu, paper" in _err(r)
    r = runner.invoke(app, ["train", "fcp", "--layout", "no_such_layout", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "no_such_layout" in _err(r)
    assert not (tmp_path / "x").exists()


def test_eval_needs_two_agents_and_real_populations(tmp_path):
    r = runner.invoke(app, ["eval", "--a", str(tmp_path)])
    assert r.exit_code == 2 and "give --a and --b" in _err(r)
    r = runner.invoke(app, ["eval", "crossplay", str(tmp_path)])
    assert r.exit_code == 2 and "not a population" in _err(r)


def test_compiled_programs_are_kept_where_the_user_says(tmp_path):
    assert compilation_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "gamma-coop" / "xla"
    assert compilation_cache_dir({}).parts[-3:] == (".cache", "gamma-coop", "xla")
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": str(tmp_path)}) is None  # JAX reads it itself
    assert compilation_cache_dir({"JAX_ENABLE_COMPILATION_CACHE": "false"}) is None


def test_a_command_keeps_its_compiled_programs_in_the_cache(tmp_path):
    # a fresh process, as `gamma` is: JAX must not be imported before the command sets the cache's directory
    import subprocess
    import sys
    script = ("from gamma_coop.cli import app\n"
              "try:\n    app(['train', 'selfplay', '--help'])\nexcept SystemExit:\n    pass\n"
              "import jax\nprint(jax.config.jax_compilation_cache_dir,"
              " jax.config.jax_persistent_cache_min_compile_time_secs)")
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    for own_threshold, kept in ((None, "0.0"), ("2.5", "2.5")):  # every program is kept, unless the user says
        run_env = env if own_threshold is None else {**env, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": own_threshold}
        out = subprocess.run([sys.executable, "-c", script], env=run_env, capture_output=True, text=True, check=True)
        assert out.stdout.strip().splitlines()[-1].split() == [str(tmp_path / "gamma-coop" / "xla"), kept]


def test_python_m_lists_every_command_of_every_group():
    import subprocess
    import sys

    import typer.main
    group = typer.main.get_command(app)
    top = subprocess.run([sys.executable, "-m", "gamma_coop.cli", "--help"], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "COLUMNS": "200"})
    assert top.returncode == 0, top.stderr
    assert set(group.commands) >= {"run", "play", "layouts", "render", "demo", "data", "train", "eval", "vae", "bench",
                                   "study"}
    for name, command in group.commands.items():
        assert f" {name} " in top.stdout, name
        for sub in getattr(command, "commands", {}):  # a group: its help lists each of its commands
            r = runner.invoke(app, [name, "--help"], env={"COLUMNS": "200"})
            assert f" {sub} " in r.output, (name, sub)


def test_paths_that_look_like_markup_print_as_written_and_ports_are_checked(tmp_path):
    weird = tmp_path / "[/x]:x:[bold]"
    r = runner.invoke(app, ["train", "vae", "--data", str(weird / "d.npz"), "--out", str(tmp_path / "v")])
    assert r.exit_code == 2 and "[/x]:x:[bold]" in _err(r) and "MarkupError" not in _err(r)
    r = runner.invoke(app, ["train", "selfplay", "--steps", str(10 ** 15), "--out", str(tmp_path / "s")])
    assert r.exit_code == 2 and not (tmp_path / "s").exists()   # absurd: refused before any work
    r = runner.invoke(app, ["play", "--port", "99999"])
    assert r.exit_code == 2 and "65535" in _err(r)


def test_ctrl_c_says_what_was_kept_and_how_to_continue(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "sp"
    process = subprocess.Popen([sys.executable, "-m", "gamma_coop.cli", "train", "selfplay", "--seeds", "1",
                                "--steps", "2000000", "--out", str(out)], stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "JAX_PLATFORMS": "cpu"})
    deadline = time.monotonic() + 240
    while not any(out.rglob("checkpoint*.npz")) and time.monotonic() < deadline:  # the first call is done
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode != 0
    assert "interrupted" in stderr and "--resume" in stderr, stderr[-500:]
    assert "2,000,000 env steps become 2,007,040" in stderr  # whole calls of 32 x 128 x 10 steps: said, not silent


def test_a_ctrl_c_lost_in_a_garbage_collector_callback_still_stops_the_run_at_its_next_checkpoint(tmp_path):
    """CI saw `gamma train` go on after Ctrl-C: the signal landed in JAX's gc callback, where Python drops the
    KeyboardInterrupt ("Exception ignored in: _xla_gc_callback"). The run must stop once its checkpoint is written."""
    import gc
    import signal
    import sys

    import jax.numpy as jnp
    import pytest

    from gamma_coop.cli.app import _interrupted
    from gamma_coop.training import STOP, ResumableRun

    def ctrl_c_lands_here(phase, info):  # once, in the next collection
        gc.callbacks.remove(ctrl_c_lands_here)
        _interrupted(signal.SIGINT, None)

    previous, unraisable, dropped = signal.getsignal(signal.SIGINT), sys.unraisablehook, []
    gc.callbacks.append(ctrl_c_lands_here)
    sys.unraisablehook = lambda exc: dropped.append(exc.exc_type)
    try:
        gc.collect()
        sys.unraisablehook = unraisable
        assert dropped == [KeyboardInterrupt]  # the handler's, dropped: Python would print it and go on
        run = ResumableRun(tmp_path / "run", {}, resume=False, what="run", counter="call")
        state, history, _ = run.restore({"w": jnp.zeros(3)})
        with pytest.raises(KeyboardInterrupt):
            run.save(state, history + [{"call": 1, "loss": 1.0}], 1)
        assert run.checkpoint.exists() and (run.folder / "metrics.csv").exists()  # what was done is kept
    finally:
        sys.unraisablehook = unraisable
        signal.signal(signal.SIGINT, previous)
        STOP.clear()


def test_an_output_that_cannot_be_written_is_refused_before_the_work(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for args in (["render", "--out", str(blocker / "x.gif")],
                 ["eval", "crossplay", str(tmp_path), "--out", str(blocker / "heat")],
                 ["bench", "env", "--json", str(blocker / "b.json")],
                 ["train", "selfplay", "--steps", "1000", "--out", str(blocker / "run")]):
        r = runner.invoke(app, args)
        said = " ".join(_err(r).replace("│", " ").split())  # click's error box wraps the message
        assert r.exit_code == 2 and "is a file, not a folder" in said, (args, said)
    assert blocker.read_text() == "" and sorted(tmp_path.iterdir()) == [blocker]


def test_every_command_shows_examples_that_parse(tmp_path, monkeypatch):
    import shlex

    import typer

    from gamma_coop.cli.examples import EXAMPLES
    monkeypatch.chdir(tmp_path)  # the examples' outputs are checked for writability, never written
    root = typer.main.get_command(app)

    def leaves(cmd, path=()):
        for name, sub in getattr(cmd, "commands", {}).items():
            yield from leaves(sub, path + (name,))
        if path and (not getattr(cmd, "commands", None) or cmd.invoke_without_command):
            yield " ".join(path), cmd

    commands = dict(leaves(root))
    assert set(commands) == set(EXAMPLES)
    for path, cmd in commands.items():
        assert "Examples:" in cmd.epilog
        for example in EXAMPLES[path]:
            words = shlex.split(example)
            assert words[:1 + len(path.split())] == ["gamma", *path.split()], example
            cmd.make_context(path, words[1 + len(path.split()):])  # unknown or missing options raise

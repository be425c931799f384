"""The `gamma` command's memory allocator: which environment restarts the process under tcmalloc, and that the
restarted process runs under it (where tcmalloc is installed)."""

import os
import subprocess
import sys

import pytest

from gamma_coop import allocator
from gamma_coop.allocator import RESTARTED, in_use, restart_environment

FOUND = {"tcmalloc_minimal": "/usr/lib/libtcmalloc_minimal.so.4"}.get


def test_tcmalloc_is_preloaded_by_default_where_installed():
    env = restart_environment({"PATH": "/bin"}, FOUND, platform="linux")
    assert env == {"PATH": "/bin", "LD_PRELOAD": "/usr/lib/libtcmalloc_minimal.so.4", RESTARTED: "1"}


def test_a_preload_already_set_is_kept_after_the_allocator():
    env = restart_environment({"LD_PRELOAD": "/opt/libother.so"}, FOUND, platform="linux")
    assert env["LD_PRELOAD"] == "/usr/lib/libtcmalloc_minimal.so.4 /opt/libother.so"


@pytest.mark.parametrize("environ", [
    {"GAMMA_ALLOCATOR": "system"},                                  # glibc's, asked for
    {"GAMMA_ALLOCATOR": " System "},                                # spelled loosely
    {RESTARTED: "1"},                                               # this process is the restart: never twice
    {"LD_PRELOAD": "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"},    # the user's own allocator wins
])
def test_no_restart(environ):
    assert restart_environment(environ, FOUND, platform="linux") is None


def test_no_restart_when_tcmalloc_is_not_installed_or_not_on_linux():
    assert restart_environment({}, lambda name: None) is None
    assert restart_environment({}, FOUND, platform="darwin") is None


def test_an_unknown_allocator_is_one_clear_error():
    with pytest.raises(ValueError, match="GAMMA_ALLOCATOR must be one of tcmalloc, system, not 'jemalloc'"):
        restart_environment({"GAMMA_ALLOCATOR": "jemalloc"}, FOUND, platform="linux")


def test_in_use_reads_the_mapped_libraries():
    maps = "7f00-7f10 r-xp 0 08:01 1 /usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4.5.10\n"
    assert in_use(maps) == "tcmalloc"
    assert in_use("7f00-7f10 r-xp 0 08:01 1 /usr/lib/x86_64-linux-gnu/libc.so.6\n") == "system"


def test_the_command_restarts_only_for_a_command(monkeypatch):
    from gamma_coop import cli
    calls = []
    monkeypatch.setattr(allocator, "restart_with_allocator", lambda argv, exe, program: calls.append((argv, program)))
    monkeypatch.setattr(cli, "app", lambda prog_name: None)
    for argv in (["/venv/bin/gamma", "--help"], ["/venv/bin/gamma", "layouts"]):
        monkeypatch.setattr(sys, "argv", argv)
        cli.main()
    assert calls == [(["layouts"], "/venv/bin/gamma")]  # restarted as the script that started it


@pytest.mark.skipif(restart_environment({}) is None, reason="tcmalloc is not installed here")
def test_the_restarted_process_runs_under_tcmalloc():
    code = "import sys; from gamma_coop.allocator import restart_with_allocator as r; " \
           "r([], sys.executable, module='gamma_coop.allocator'); print('not restarted')"
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", RESTARTED, "GAMMA_ALLOCATOR")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "tcmalloc", out.stderr
    plain = subprocess.run([sys.executable, "-m", "gamma_coop.allocator"], env=env, capture_output=True, text=True,
                           timeout=60)
    assert plain.stdout.strip() == "system"


@pytest.mark.skipif(restart_environment({}) is None, reason="tcmalloc is not installed here")
def test_the_restart_keeps_the_command_line_of_the_script_that_started_it(tmp_path):
    # `gamma run ...` restarted is still `.../gamma run ...` to ps and pkill, not `python -m gamma_coop.cli run`
    script = tmp_path / "gamma"
    script.write_text(f"#!{sys.executable}\nimport sys\nfrom gamma_coop.allocator import in_use, restart_with_allocator\n"
                      "restart_with_allocator(sys.argv[1:], sys.executable, program=sys.argv[0])\n"
                      "print(in_use(), open('/proc/self/cmdline').read().split('\\0')[1:3])\n")
    script.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", RESTARTED, "GAMMA_ALLOCATOR")}
    out = subprocess.run([str(script), "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.split(None, 1) == ["tcmalloc", f"{[str(script), '--help']}\n"], out.stdout + out.stderr

"""Progress lines of long jobs: the ETA is paced by the steps after the first, which holds the compilation."""

import io

from rich.console import Console

from gamma_coop import progress


def test_the_eta_leaves_out_the_first_steps_compilation(monkeypatch):
    clock = iter([100.0, 101.0, 102.0, 103.0])  # end of steps 1 (after 100 s of compiling), 2, 3, 4
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    with progress.track("train", 10, "calls", console=Console(file=out, width=200)) as update:
        for _ in range(4):
            update("return 1.0")
    lines = [line for line in out.getvalue().splitlines() if line]
    assert lines[0] == "train: calls 1/10  return 1.0  ETA after the next step"
    assert lines[1:] == ["train: calls 2/10  return 1.0  ETA 8 s", "train: calls 3/10  return 1.0  ETA 7 s",
                         "train: calls 4/10  return 1.0  ETA 6 s"]

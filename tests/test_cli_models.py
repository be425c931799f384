"""The data / BC / VAE commands end to end on a tiny untrained population, and their refusals."""

import json

from typer.testing import CliRunner

from factories import tiny_population
from gamma_coop.cli import app

runner = CliRunner()


def test_collect_bc_vae_finetune_eval(tmp_path):
    pop = tiny_population(tmp_path / "pop")
    data = tmp_path / "data.npz"
    r = runner.invoke(app, ["data", "collect", "--population", str(pop), "--episodes", "8", "--heldout-episodes", "2",
                            "--out", str(data)])
    assert r.exit_code == 0, r.output
    assert "train" in r.output and "heldout" in r.output
    r = runner.invoke(app, ["data", "collect", "--population", str(pop), "--episodes", "8", "--out", str(data)])
    assert r.exit_code == 2 and "exists" in r.output
    r = runner.invoke(app, ["train", "bc", "--data", str(data), "--split", "train", "--max-epochs", "2",
                            "--out", str(tmp_path / "bc")])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "bc" / "manifest.json").read_text())["method"] == "bc"
    before = (pop / "manifest.json").read_bytes()
    for out in (tmp_path / "bc", pop):  # a second run, or another artifact in --out: refused, nothing replaced
        r = runner.invoke(app, ["train", "bc", "--data", str(data), "--max-epochs", "1", "--out", str(out)])
        assert r.exit_code == 2 and "already holds" in r.output, r.output
    assert (pop / "manifest.json").read_bytes() == before
    r = runner.invoke(app, ["train", "vae", "--data", str(data), "--epochs", "2", "--kl-target", "150",
                            "--beta-schedule", "linear", "--beta-end", "0.5", "--out", str(tmp_path / "vae")])
    assert r.exit_code == 0, r.output
    assert "KL target" in r.output
    betas = [line.split(",")[1] for line in (tmp_path / "vae" / "metrics.csv").read_text().splitlines()[1:]]
    assert [float(b) for b in betas] == [0.01, 0.5]  # annealed from 0.01 to --beta-end
    r = runner.invoke(app, ["vae", "eval", "--vae", str(tmp_path / "vae"), "--data", str(data),
                            "--bc", str(tmp_path / "bc"), "--samplers", "prior", "--samples", "2"])
    assert r.exit_code == 0, r.output
    assert "BC" in r.output and "under z ~ prior" in r.output
    r = runner.invoke(app, ["vae", "eval", "--vae", str(tmp_path / "vae"), "--validation"])
    assert r.exit_code == 0 and "validation trajectories" in r.output, r.output
    r = runner.invoke(app, ["vae", "finetune", "--vae", str(tmp_path / "vae"), "--human-data", str(data),
                            "--mode", "xft", "--out", str(tmp_path / "ft")])
    assert r.exit_code == 2 and "--mode must be one of dft, fft" in r.output
    r = runner.invoke(app, ["vae", "finetune", "--vae", str(tmp_path / "vae"), "--human-data", str(data),
                            "--mode", "fft", "--epochs", "1", "--out", str(tmp_path / "ft")])
    assert r.exit_code == 0 and "z_bar" in r.output, r.output
    r = runner.invoke(app, ["vae", "eval", "--vae", str(tmp_path / "ft"), "--data", str(data),
                            "--samplers", "human", "--samples", "2"])
    assert r.exit_code == 0 and "under z ~ human" in r.output, r.output


def test_bad_data_and_models_are_refused(tmp_path):
    r = runner.invoke(app, ["train", "bc", "--data", "human:validation", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "splits train, test" in r.output
    r = runner.invoke(app, ["train", "vae", "--data", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "no such trajectory file" in r.output
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    r = runner.invoke(app, ["train", "bc", "--data", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "corrupt" in r.output
    r = runner.invoke(app, ["vae", "eval", "--vae", str(tmp_path), "--data", "human:test"])
    assert r.exit_code == 2 and "not a VAE" in r.output


def test_long_steps_say_what_they_are_doing_and_how_long_it_took(tmp_path, monkeypatch):
    import io

    from rich.console import Console

    from gamma_coop.cli import common
    log = io.StringIO()
    monkeypatch.setattr(common, "err_console", Console(file=log, width=200))  # a log, not a terminal
    with common.working("cross-play of 3 members (18 episodes)"):
        said_before = log.getvalue()
    assert said_before == "cross-play of 3 members (18 episodes) ...\n"  # before the work
    assert log.getvalue().splitlines()[1].startswith("cross-play of 3 members (18 episodes): done in ")
    # and the commands that take long use it (render here; eval and eval crossplay the same way)
    monkeypatch.undo()
    r = runner.invoke(app, ["render", "--steps", "3", "--out", str(tmp_path / "x.gif")])
    said = r.output.splitlines()
    assert r.exit_code == 0 and said[0] == "rendering 3 steps of cramped_room ..." and "done in" in said[1], said


def test_train_vae_serves_the_kl_target_of_its_datas_population(tmp_path, monkeypatch):
    """The KL-target rule of `gamma run` (7 for forced_coordination's CoMeDi data, 32 otherwise) on `gamma train
    vae` too: the population is the one `gamma data collect` recorded in the trajectories; --kl-target wins."""
    import gamma_coop.generative.vae as vae_module
    served = []

    def train_vae(seqs, cfg, out, **kwargs):  # stands in for training: only the configuration is checked
        served.append(cfg.kl_target)
        raise ValueError("stop here")
    monkeypatch.setattr(vae_module, "train_vae", train_vae)
    for layout, method in (("forced_coordination", "comedi"), ("forced_coordination", "fcp"),
                           ("cramped_room", "comedi")):
        pop = tiny_population(tmp_path / f"{layout}-{method}", method=method, layout=layout)
        data = tmp_path / f"{layout}-{method}.npz"
        r = runner.invoke(app, ["data", "collect", "--population", str(pop), "--episodes", "2", "--out", str(data)])
        assert r.exit_code == 0, r.output
        r = runner.invoke(app, ["train", "vae", "--data", str(data), "--out", str(tmp_path / "vae")])
        assert r.exit_code == 2 and "stop here" in r.output, r.output
    r = runner.invoke(app, ["train", "vae", "--data", str(tmp_path / "forced_coordination-comedi.npz"),
                            "--kl-target", "15", "--out", str(tmp_path / "vae")])
    assert r.exit_code == 2 and "stop here" in r.output, r.output
    assert served == [7, 32, 32, 15]

"""`gamma grid`: its configuration, the across-layout count of hypotheses, the paper's Figure 3 chart and the
combined report, on results documents with known outcomes."""

import math

import pytest
from typer.testing import CliRunner

from gamma_coop.cli import app
from gamma_coop.evaluation import plots
from gamma_coop.evaluation.report import write_grid_report
from gamma_coop.evaluation.stats import across_layouts, normalised_summary
from gamma_coop.grid import GRID_METHODS, GridConfig, parse_layouts
from gamma_coop.overcooked.layouts import PAPER_LAYOUTS
from test_stats_report import make_results

CLEAR_WIN = {"FCP": ("baseline", None, 40.0), "FCP+GAMMA": ("gamma", "FCP", 90.0),
             "PPO-BC": ("baseline", None, 60.0)}
NO_WIN = {"FCP": ("baseline", None, 70.0), "FCP+GAMMA": ("gamma", "FCP", 40.0),
          "PPO-BC": ("baseline", None, 60.0)}


def grid_document():
    win = make_results(0, CLEAR_WIN, layout="cramped_room", seeds=5)
    lose = make_results(1, NO_WIN, layout="coordination_ring", seeds=5)
    no_human = make_results(2, CLEAR_WIN, layout="multi_strategy_counter", seeds=5)
    no_human["partners"] = ["heldout"]
    for doc in (win, lose):
        doc["proxy"] = "bc_test"
        doc["methods"]["PPO-BC"]["exploits_proxy"] = True
    no_human["methods"].pop("PPO-BC")
    cfg = {"preset": "quick", "methods": list(CLEAR_WIN), "layouts": [d["layout"] for d in (win, lose, no_human)]}
    return {"config": cfg, "layouts": [win, lose, no_human], "wall_s": 12.0}


def test_across_layouts_counts_where_each_hypothesis_holds():
    documents = grid_document()["layouts"]
    heldout = across_layouts(documents, "heldout")
    significant, tested = heldout[("FCP+GAMMA", "FCP")]
    assert tested == ["cramped_room", "coordination_ring", "multi_strategy_counter"]
    assert significant == ["cramped_room", "multi_strategy_counter"]  # +50 at SE ~2 on both; -30 on the ring
    proxy = across_layouts(documents, "bc_test")
    assert proxy[("FCP+GAMMA", "FCP")] == (["cramped_room"], ["cramped_room", "coordination_ring"])
    assert not any("PPO-BC" in pair for pair in proxy)  # not judged on the proxy it was trained against


def test_layout_bars_leave_out_methods_not_judged_on_the_proxy(tmp_path, monkeypatch):
    drawn = {}
    original = plots._grouped_bars

    def spy(ax, groups, values, colours=None):
        drawn.update(groups=groups, values=values, colours=colours)
        return original(ax, groups, values, colours)

    monkeypatch.setattr(plots, "_grouped_bars", spy)
    documents = grid_document()["layouts"]
    assert plots.layout_bars(documents, "bc_test", tmp_path / "proxy.png").stat().st_size > 0
    assert drawn["groups"] == ["cramped_room", "coordination_ring"]  # only layouts with the proxy
    assert list(drawn["values"]) == ["FCP", "FCP+GAMMA"]
    assert drawn["values"]["FCP+GAMMA"][0][0] == pytest.approx(1.0)  # the best of the layout
    proxy_colours = drawn["colours"]
    plots.layout_bars(documents, "heldout", tmp_path / "heldout.png")
    assert all(drawn["colours"][name] == proxy_colours[name] for name in ("FCP", "FCP+GAMMA", "PPO-BC"))
    assert drawn["groups"] == ["cramped_room", "coordination_ring", "multi_strategy_counter"]
    assert list(drawn["values"]) == ["FCP", "FCP+GAMMA", "PPO-BC"]
    assert all(math.isnan(x) for x in drawn["values"]["PPO-BC"][2])  # nan where a layout lacks the method


def test_grid_report_has_every_layout_and_the_across_layout_line(tmp_path):
    grid = grid_document()
    grid["layouts"][0]["out"] = str(tmp_path.parent / "cramped_room")
    report = write_grid_report(grid, tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "full report with figures: [../cramped_room/report/report.md](../cramped_room/report/report.md)" in md
    assert '<a href="../cramped_room/report/report.html">' in report.read_text()  # each layout's own report
    for layout in ("cramped_room", "coordination_ring", "multi_strategy_counter"):
        assert f"## Layout {layout}" in md
    assert "| FCP+GAMMA > FCP | heldout | **2 of 3** | cramped_room, multi_strategy_counter |" in md
    assert "| FCP+GAMMA > FCP | bc_test | **1 of 2** | cramped_room |" in md
    assert ("Evaluation partners: bc_test = the human proxy (BC of the 2019 human test trials); "
            "heldout = the held-out FCP seed." in md)  # what the tables' partner names stand for
    assert (tmp_path / "figures" / "layouts_bc_test.png").is_file()
    import numpy as np
    fcp = grid_document()["layouts"][0]["methods"]["FCP"]["final"]
    sds = " | ".join(f"{np.std(fcp[p], ddof=1):.1f}" for p in ("bc_test", "heldout"))
    assert f"| cramped_room | FCP | {sds} |" in md  # the seed-to-seed spread
    assert report.read_text().count("data:image/png;base64") == 2
    # at a glance: methods x layouts; PPO-BC not judged on the proxy it was trained against
    assert "| method | cramped_room | coordination_ring | normalised, mean over layouts (n) |" in md
    glance_proxy = md.split("### with bc_test")[1].split("![")[0]
    assert "| FCP+GAMMA | **85.6 ± 2.1** | 39.2 ± 1.1 |" in glance_proxy and "PPO-BC" not in glance_proxy
    glance_heldout = md.split("### with heldout")[1].split("![")[0]
    assert "| PPO-BC | 58.2 ± 1.1 | 57.9 ± 1.9 | - | 0.73 ± 0.02 (2) | 0.73 ± 0.02 |" in glance_heldout
    # PPO-BC did not run on multi_strategy_counter: beside each method's own mean, the mean over the two layouts
    # where every method ran
    assert ("| normalised, mean over layouts (n) | normalised, mean over the 2 layouts with every method |"
            in glance_heldout)
    fcp_common = normalised_summary(grid_document()["layouts"][:2], "heldout")["FCP"]
    fcp_row = next(line for line in glance_heldout.splitlines() if line.startswith("| FCP |"))
    assert fcp_row.endswith(f"(3) | {fcp_common[0]:.2f} ± {fcp_common[1]:.2f} |")


def test_grid_report_sums_the_stage_times_per_kind(tmp_path):
    grid = grid_document()
    grid["layouts"][0]["stages"] = {"population-fcp": 100.0, "population-mep": 50.0, "vae-fcp": 200.0,
                                    "vae-mep-dft": 7.0, "cooperator-fcp": 30.0, "cooperator-fcp-gamma": 40.0}
    write_grid_report(grid, tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "| stage kind | cramped_room | coordination_ring | multi_strategy_counter | all layouts |" in md
    assert "| population | 150 | 120 | 120 | **390** |" in md
    assert "| vae fine-tuning | 7 | - | - | **7** |" in md and "| vae | 200 | 200 | 200 | **600** |" in md
    assert "| cooperator | 70 | - | - | **70** |" in md
    assert "| **total** | **427** | **330** | **330** | **1087** |" in md


def test_grid_config_and_layouts():
    assert parse_layouts("all") == PAPER_LAYOUTS and len(PAPER_LAYOUTS) == 6
    assert parse_layouts("cramped_room, coordination_ring") == ("cramped_room", "coordination_ring")
    cfg = GridConfig(layouts=("cramped_room",), sizes={"eval_episodes": 3})
    run = cfg.run_config("cramped_room")
    assert run.methods == GRID_METHODS and run.seeds == 5 and run.eval_episodes == 3
    with pytest.raises(ValueError, match="twice"):
        GridConfig(layouts=("cramped_room", "cramped_room"))


def test_grid_refuses_an_unknown_layout_or_method_before_any_work(tmp_path):
    r = CliRunner().invoke(app, ["grid", "--layouts", "cramped_room,nowhere", "--out", str(tmp_path / "g")])
    assert r.exit_code == 2 and "nowhere" in r.output
    r = CliRunner().invoke(app, ["grid", "--layouts", "cramped_room", "--methods", "FCP,NOPE",
                                 "--out", str(tmp_path / "g")])
    assert r.exit_code == 2 and "NOPE" in r.output
    assert not (tmp_path / "g").exists()


def test_in_this_process_each_run_writes_its_results_before_the_next_one_starts(tmp_path, monkeypatch):
    """A grid run in this process leaves each finished layout's results.json (what `gamma zoo build` reads) before
    the next layout trains; a parallel executor gets every run's stages at once."""
    from rich.console import Console
    from gamma_coop.execution import LocalExecutor
    from gamma_coop.experiment import RunConfig, plan
    seen = []  # per call of the stage runner: the runs it got, the layouts with results.json then, labelled

    def stages(batch, resume, console, executor, labelled):
        seen.append(([out.name for _, out in batch], sorted(p.parent.name for p in tmp_path.glob("*/results.json")),
                     labelled))
        return [{"layout": cfg.layout} for cfg, _ in batch]
    monkeypatch.setattr(plan, "_run_stages", stages)
    monkeypatch.setattr("gamma_coop.evaluation.report.write_report", lambda results, out: None)
    layouts = ("cramped_room", "coordination_ring")
    runs = [(RunConfig.for_preset("quick", layout=layout), tmp_path / layout) for layout in layouts]
    finished = []
    documents = plan.run_experiments(runs, console=Console(quiet=True), executor=LocalExecutor(Console(quiet=True)),
                                     after_each=lambda docs: finished.append(len(docs)))
    assert seen == [(["cramped_room"], [], True), (["coordination_ring"], ["cramped_room"], True)]
    assert finished == [1, 2] and [d["layout"] for d in documents] == list(layouts)

    class Parallel:  # like RayExecutor: stages run after submit, at wait
        def submit(self, task):
            pass

        def wait(self):
            pass
    for path in tmp_path.glob("*/results.json"):
        path.unlink()
    seen.clear(), finished.clear()
    plan.run_experiments(runs, console=Console(quiet=True), executor=Parallel(),
                         after_each=lambda docs: finished.append(len(docs)))
    assert seen == [(["cramped_room", "coordination_ring"], [], True)] and finished == [2]

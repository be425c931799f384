"""The fidelity fixes of the replicated experiment: independent random streams per stage, a shaping horizon that
scales with the budget, evaluation episodes keyed by the partner's name, and the official PPO settings in the
paper preset."""

import dataclasses

import pytest
from rich.console import Console

from gamma_coop.evaluation.cooperators import evaluate_cooperator
from gamma_coop.partners.population import load_population
from gamma_coop.experiment import RunConfig, Stages, stage_seed
from gamma_coop.experiment.plan import submit
from gamma_coop.presets import OFFICIAL_PPO, comedi_config, cooperator_config, selfplay_config
from gamma_coop.zoo import zoo_path

ALL = ("FCP", "MEP", "CoMeDi", "PPO-BC", "FCP+GAMMA", "MEP+GAMMA", "CoMeDi+GAMMA", "GAMMA-HA-DFT", "GAMMA-HA-FFT")


class _Recorder:
    """An executor that keeps the submitted stages and runs none of them."""

    def __init__(self):
        self.tasks = []

    def submit(self, task):
        self.tasks.append(task)

    def wait(self):
        pass


def _stage_seeds(tmp_path, **overrides) -> dict[str, int]:
    """Every submitted stage's seed (the one its configuration records), by stage name."""
    cfg = RunConfig.for_preset("quick", layout="cramped_room", methods=ALL, **overrides)
    recorder = _Recorder()
    submit(cfg, Stages(tmp_path, False, Console(quiet=True), recorder))

    def seed_of(config):
        if "seed" in config:
            return config["seed"]
        inner = config.get("job") or config.get("vae")
        return inner["seed"] if inner else None
    return {task.label.split(") ", 1)[1]: seed_of(task.config) for task in recorder.tasks}


def test_every_upstream_stage_draws_from_its_own_stream(tmp_path):
    seeds = _stage_seeds(tmp_path / "a")
    upstream = {name: s for name, s in seeds.items()
                if name.split("-")[0] in ("population", "dataset", "vae", "bc", "coverage")}
    assert {"population-fcp", "population-mep", "population-comedi", "dataset-fcp", "vae-fcp", "vae-mep-dft",
            "bc-train", "bc-test"} <= set(upstream)
    assert len(set(upstream.values())) == len(upstream), upstream  # no two share a stream
    # the shared streams are shared on purpose: common random numbers across methods
    assert len({s for name, s in seeds.items() if name.startswith("cooperator-")}) == 1
    assert len({s for name, s in seeds.items() if name.startswith("evaluation-")}) == 1


def test_a_base_seed_redraws_the_upstream_stages_and_keeps_the_human_proxy(tmp_path):
    zero, one = _stage_seeds(tmp_path / "a"), _stage_seeds(tmp_path / "b", seed=1)
    for name in zero:
        if name.startswith("bc-"):
            assert zero[name] == one[name], name  # the human data and its BC models are fixed
        elif zero[name] is not None:
            assert zero[name] != one[name], name
    assert _stage_seeds(tmp_path / "c", proxy_seed=3)["bc-test"] != zero["bc-test"]
    assert stage_seed(0, "population-fcp") == stage_seed(0, "population-fcp")  # a pure function


@pytest.mark.parametrize("preset", ["quick", "cpu", "paper"])
def test_the_shaping_horizon_is_a_share_of_the_budget(preset):
    for make in (cooperator_config, selfplay_config, comedi_config):
        default = make(preset)
        share = default.shaping_horizon / default.total_steps
        halved = make(preset, total_steps=default.total_steps // 2)
        assert halved.total_steps == default.total_steps // 2
        assert halved.shaping_horizon == pytest.approx(share * halved.total_steps, abs=1)
    # the presets' own budgets keep their horizons
    assert (cooperator_config("quick").total_steps, cooperator_config("quick").shaping_horizon) == (1_000_000, 500_000)
    assert selfplay_config("quick").shaping_horizon == 1_000_000


def test_the_pipeline_scales_the_cooperators_shaping_with_its_steps(tmp_path):
    cfg = RunConfig.for_preset("quick", layout="cramped_room", methods=("FCP",), cooperator_steps=200_000)
    recorder = _Recorder()
    submit(cfg, Stages(tmp_path, False, Console(quiet=True), recorder))
    (coop,) = [t for t in recorder.tasks if "cooperator-fcp" in t.label]
    ppo = coop.config["job"]["ppo"]
    assert (ppo["total_steps"], ppo["shaping_horizon"]) == (200_000, 100_000)


def test_the_paper_preset_uses_the_official_ppo_settings():
    for cfg in (cooperator_config("paper"), selfplay_config("paper")):
        assert {k: getattr(cfg, k) for k in OFFICIAL_PPO} == OFFICIAL_PPO
        assert (cfg.minibatches, cfg.anneal_lr, cfg.value_loss, cfg.value_norm, cfg.max_grad_norm) == \
            (1, False, "huber", True, 10.0)
    assert not cooperator_config("paper").random_start  # the official Cooperator starts from fixed cells
    assert selfplay_config("paper").random_start        # its self-play agents use random starts


def test_the_cpu_preset_is_quick_with_the_papers_population_and_a_recurrent_cooperator(tmp_path):
    from gamma_coop.presets import CPU_COOPERATOR_STEPS, population_sizes, vae_config
    cpu, quick = cooperator_config("cpu"), cooperator_config("quick")
    assert cpu.net.gru == 64 and quick.net.gru == 0 and cpu.chunk_len == 16
    assert dataclasses.replace(cpu.net, gru=0) == quick.net  # the quick MLP, with memory after it
    assert cpu.total_steps == CPU_COOPERATOR_STEPS and cpu.shaping_horizon == CPU_COOPERATOR_STEPS // 2
    assert (population_sizes("cpu")["fcp_seeds"], population_sizes("cpu")["heldout"]) == (10, 2)  # 8 train
    assert selfplay_config("cpu") == selfplay_config("quick") and vae_config("cpu") == vae_config("quick")
    cfg = RunConfig.for_preset("cpu", layout="cramped_room", methods=("FCP", "FCP+GAMMA"))
    recorder = _Recorder()
    submit(cfg, Stages(tmp_path, False, Console(quiet=True), recorder))
    (coop,) = [t for t in recorder.tasks if "cooperator-fcp-gamma" in t.label]
    assert coop.config["job"]["ppo"]["net"]["gru"] == 64
    (population,) = [t for t in recorder.tasks if "population-fcp" in t.label]
    assert (population.config["runs"], population.config["heldout"]) == (10, 2)


@pytest.mark.parametrize("preset,layout,steps", [("cpu", "forced_coordination", 5_000_000),
                                                  ("cpu", "counter_circuit_o_1order", 5_000_000),
                                                  ("cpu", "cramped_room", 1_000_000),
                                                  ("quick", "forced_coordination", 1_000_000)])
def test_the_cpu_preset_trains_the_self_play_searchs_budget_where_1m_steps_had_barely_begun(tmp_path, preset,
                                                                                               layout, steps):
    # results/replicated/stage2/selfplay/selfplay.md: 5M is the first budget whose final member reached 100 there
    recorder = _Recorder()
    submit(RunConfig.for_preset(preset, layout=layout, methods=("FCP",)), Stages(tmp_path, False,
                                                                                Console(quiet=True), recorder))
    (population,) = [t for t in recorder.tasks if "population-fcp" in t.label]
    ppo = population.config["ppo"]
    assert ppo["total_steps"] == steps and ppo["shaping_horizon"] == round(2 / 3 * steps)
    assert RunConfig.for_preset(preset, layout=layout, population_steps=300_000).population_steps == 300_000


def test_a_partners_evaluation_does_not_depend_on_the_other_partners():
    coop = zoo_path("cramped_room/FCP+GAMMA")
    partners = {name: load_population(zoo_path(spec)).agent("all")
                for name, spec in (("dft", "cramped_room/GAMMA-HA-DFT"), ("proxy", "cramped_room/bc_test"))}
    both = evaluate_cooperator(coop, partners, episodes=4, curve_episodes=4, seed=0)
    alone = evaluate_cooperator(coop, {"proxy": partners["proxy"]}, episodes=4, curve_episodes=4, seed=0)
    swapped = evaluate_cooperator(coop, dict(reversed(list(partners.items()))), episodes=4, curve_episodes=4, seed=0)
    assert both["final"]["proxy"] == alone["final"]["proxy"] == swapped["final"]["proxy"]
    assert both["final"]["dft"] == swapped["final"]["dft"]
    assert both["final"]["proxy"] != evaluate_cooperator(coop, {"proxy": partners["proxy"]}, episodes=4,
                                                         curve_episodes=4, seed=1)["final"]["proxy"]

"""`gamma run`: the paper's experiment on one layout, end to end, each stage cached.

    populations (FCP always: its held-out seeds are evaluation partners; MEP, CoMeDi when a method needs them)
    -> BC models of the human train / test splits (bc_train: PPO-BC's partner; bc_test: the human proxy)
    -> datasets of the populations -> VAEs (per population; one on human data for PPO-BC+GAMMA)
    -> GAMMA-HA fine-tuning of the FCP VAE (DFT, FFT) -> Cooperators -> evaluation -> report.

Every stage is cached by its record (`stages`): a rerun keeps what is done, `--resume` continues what was
interrupted (populations, VAEs and Cooperators checkpoint after every jitted call / epoch; the short stages start
over), a changed configuration is refused.

    methods.py   the methods and what each one's Cooperator trains with
    config.py    RunConfig: everything a run decides, from a preset
    stages.py    stage ids, random streams (stage_seed), the records that cache them
    builders.py  one builder per stage kind: its configuration, what it reads, how it is built
    plan.py      submit every stage, collect the results document; run_experiment, run_experiments
"""

from gamma_coop.experiment.config import RunConfig
from gamma_coop.experiment.methods import DEFAULT_METHODS, METHODS, Method
from gamma_coop.experiment.plan import run_experiment, run_experiments
from gamma_coop.experiment.stages import PipelineError, StageId, Stages, stage_seed

__all__ = ["DEFAULT_METHODS", "METHODS", "Method", "PipelineError", "RunConfig", "StageId", "Stages",
           "run_experiment", "run_experiments", "stage_seed"]

"""`RunConfig`: everything `gamma run` decides, filled from a preset."""

from __future__ import annotations

import dataclasses
from typing import Optional

from gamma_coop.experiment.methods import DEFAULT_METHODS, METHODS
from gamma_coop.generative.vae import SCHEDULES
from gamma_coop.presets import run_sizes
from gamma_coop.rl.ppo import PPOConfig


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything `gamma run` decides. `for_preset` fills the sizes (`gamma_coop.presets.run_sizes`); any field
    can be overridden."""
    seeds: int                           # Cooperator seeds per method
    fcp_seeds: int                       # the last `heldout` of them are evaluation partners
    heldout: int
    mep_members: int                     # the last `mep_heldout` of them are evaluation partners
    mep_heldout: int
    comedi_conventions: int              # the last `comedi_heldout` of them are evaluation partners
    comedi_heldout: int
    population_steps: Optional[int]      # per self-play run (None: the preset's)
    dataset_episodes: int                # among the training members (plus a quarter among the held-out ones)
    vae_epochs: Optional[int]            # None: the preset's
    vae_width: Optional[int]             # quick VAE's dense / GRU width (None: the preset's)
    vae_schedule: str                    # band (ours) | official (beta linear, best likelihood under the target)
    finetune_epochs: int
    eval_episodes: int                   # per seat, per seed, per evaluation partner (final parameters)
    curve_points: int
    layout: str = "cramped_room"
    preset: str = "quick"
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0                        # the base seed: every population, dataset, VAE and Cooperator draws from it
    proxy_seed: int = 0                  # the BC fits of the human data (bc_train, the proxy bc_test): fixed across
                                         # base seeds, as the human data is
    bc_epochs: int = 100                 # at most (early stopping)
    cooperator_steps: Optional[int] = None  # None: the preset's
    warmup_steps: Optional[int] = None   # PPO-BC's self-play warm-up (None: a fifth of the Cooperator's steps)
    mep_prioritised: bool = False        # MEP's prioritised partner sampling (else uniform, as most reimplementations)
    curve_episodes: int = 8              # the same at each learning-curve point
    ha_base: Optional[str] = None        # the VAE GAMMA-HA fine-tunes: fcp | mep (None: mep when MEP runs, else fcp)
    gamma_sampler: str = "prior"         # X+GAMMA's z: prior (N(0, I), the paper's) | aggregate (N(mean, cov) of the
                                         # encoder means on the training chunks)
    coverage: bool = True                # measure the VAEs' novelty (gamma_coop.evaluation.coverage)
    coverage_episodes: int = 200         # per set of the novelty measures
    ppo_envs: Optional[int] = None       # parallel envs of every PPO run (None: the preset's; fewer: tests, smoke runs)

    @classmethod
    def for_preset(cls, preset: str, **overrides) -> "RunConfig":
        sizes = run_sizes(preset, overrides.get("layout") or cls.layout)
        sizes.update({k: v for k, v in overrides.items() if v is not None})
        cfg = cls(preset=preset, **sizes)
        unknown = [m for m in cfg.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {', '.join(unknown)}; choose from {', '.join(METHODS)}")
        if cfg.ha_base not in (None, "fcp", "mep"):
            raise ValueError(f"ha_base must be fcp or mep, not {cfg.ha_base!r}")
        if cfg.vae_schedule not in SCHEDULES:
            raise ValueError(f"vae_schedule must be one of {', '.join(SCHEDULES)}, not {cfg.vae_schedule!r}")
        if cfg.gamma_sampler not in ("prior", "aggregate"):
            raise ValueError(f"gamma_sampler must be prior or aggregate, not {cfg.gamma_sampler!r}")
        return cfg

    def sized(self, ppo: PPOConfig) -> PPOConfig:
        """A PPO configuration of the preset with this run's `ppo_envs`."""
        return ppo if self.ppo_envs is None else dataclasses.replace(ppo, num_envs=self.ppo_envs)

    @property
    def human_adaptation_base(self) -> str:
        """The official scripts fine-tune the MEP VAE; without MEP in the run, the FCP one."""
        uses_mep = any(METHODS[m].population() == "mep" for m in self.methods)
        return self.ha_base or ("mep" if uses_mep else "fcp")

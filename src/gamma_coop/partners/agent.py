"""`Agent`: a loaded agent, the one form every rollout, trainer, evaluation and the study take.

A `Partner` says how a family of agents acts; an Agent adds its params (stacked over identities, as
`Partner.select` expects), the identities' names and the game it was trained on. `Population.agent` and
`gamma_coop.generative.partner.vae_agent` make one; `gamma_coop.sources.load(spec)` makes one of any partner source.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

from gamma_coop.partners.base import Partner


@dataclasses.dataclass(frozen=True)
class Agent:
    partner: Partner
    params: Any                        # stacked over identities
    identities: tuple[str, ...] = ()   # their names, in index order ((): unnamed)
    layout: Optional[str] = None       # the game it was trained on; None: any (scripted)
    dynamics: Optional[str] = None
    horizon: Optional[int] = None
    description: dict = dataclasses.field(default_factory=dict, compare=False)  # what it is, for manifests
    source: str = ""                   # the partner source it was loaded from ("": built in code)
    population: Any = dataclasses.field(default=None, compare=False, repr=False)  # the Population it came from

    def check_layout(self, layout: str) -> None:
        if self.layout is not None and self.layout != layout:
            raise ValueError(f"{self.source or self.partner.name}: agents of {self.layout}, not of {layout}")

"""The methods of the paper's experiment: what each one's Cooperator trains with, and the report's grouping."""

from __future__ import annotations

import dataclasses
from typing import Optional


@dataclasses.dataclass(frozen=True)
class Method:
    """What a method's Cooperator trains with: the `members` of a population, the `bc` model of the human train
    split, or the partners a `vae` decodes; `of` names which population or VAE."""
    family: str                 # "baseline" | "gamma" | "gamma-ha" | "zcond" (the report's grouping)
    trains_with: str            # "members" | "bc" | "vae"
    of: str = ""                # members: fcp | mep | comedi; vae: fcp | mep | comedi | human | ha-dft | ha-fft
    base: Optional[str] = None  # X of "X+GAMMA": the hypothesis X+GAMMA > X

    @property
    def source(self) -> tuple[str, str]:
        """(trains_with, of), as ("members", "mep")."""
        return self.trains_with, self.of

    def population(self, ha_base: str = "fcp") -> Optional[str]:
        """The population whose members (or whose dataset's VAE) it trains with; None for human-data partners.
        GAMMA-HA fine-tunes the VAE of `ha_base`."""
        kind, which = self.source
        if kind == "bc" or which == "human":
            return None
        return ha_base if which.startswith("ha-") else which

    @property
    def needs_human(self) -> bool:
        return self.trains_with == "bc" or self.of in ("human", "ha-dft", "ha-fft")

    @property
    def exploits_proxy(self) -> bool:
        """Trained against a model of the human data (PPO-BC, PPO-BC+GAMMA): the paper does not judge these with
        the human proxy, which they "can easily exploit"."""
        return self.trains_with == "bc" or (self.trains_with, self.of) == ("vae", "human")


METHODS = {
    "FCP": Method("baseline", "members", "fcp"),
    "MEP": Method("baseline", "members", "mep"),
    "CoMeDi": Method("baseline", "members", "comedi"),
    "PPO-BC": Method("baseline", "bc"),
    "FCP+GAMMA": Method("gamma", "vae", "fcp", "FCP"),
    "MEP+GAMMA": Method("gamma", "vae", "mep", "MEP"),
    "CoMeDi+GAMMA": Method("gamma", "vae", "comedi", "CoMeDi"),
    "PPO-BC+GAMMA": Method("gamma", "vae", "human", "PPO-BC"),
    "GAMMA-HA-DFT": Method("gamma-ha", "vae", "ha-dft"),
    "GAMMA-HA-FFT": Method("gamma-ha", "vae", "ha-fft"),
    "FCP+GAMMA-Z": Method("zcond", "vae", "fcp"),  # z-conditioned Cooperator, trained with FCP+GAMMA's partners
}
DEFAULT_METHODS = ("FCP", "FCP+GAMMA", "PPO-BC", "GAMMA-HA-DFT")

"""Partner sources: one grammar that names who plays the other seat, parsed in one place and used by the CLI,
the pipeline, Cooperator training and the study.

    population:DIR[:WHICH]   a population directory's members: FCP, MEP, CoMeDi, a BC model, a Cooperator
                             (z-conditioned ones too); WHICH is a member id, or train (the members not held
                             out) | heldout | all; without it, the caller's default
    zoo:LAYOUT/METHOD        an agent shipped with the package (`gamma zoo list`), as zoo:cramped_room/FCP+GAMMA
    vae:DIR[:SAMPLER]        VAE partners, z drawn per episode from SAMPLER: prior (N(0, I)), aggregate (N(mean,
                             cov) of the encoder means over training chunks), human, human_diag (fine-tuned)
    scripted:random | scripted:ACTION   uniformly random, or always one action (N S E W STAY INTERACT)
    human                    a person (a study's human-human round); never loaded as a Partner

`gamma eval` also takes a bare `DIR[:WHICH]` for `population:DIR[:WHICH]`. `PartnerSource.parse(spec).load()` gives a `Loaded`:
the Partner, its params (stacked over identities), the identities' names and the game it was trained on.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from pathlib import Path
from typing import Optional

import jax.numpy as jnp

from gamma_coop.artifacts import CheckpointError
from gamma_coop.generative.partner import vae_agent
from gamma_coop.generative.vae import load_vae
from gamma_coop.overcooked import ACTION_NAMES
from gamma_coop.partners.base import Partner, constant_partner, random_partner
from gamma_coop.partners.population import Population, load_population
from gamma_coop.partners.rollout import Agent
from gamma_coop.partners.zcond import online_encoder, zcond_partner
from gamma_coop.zoo import ZooError, zoo_path

KINDS = ("population", "zoo", "vae", "scripted", "human")
HUMAN = "human"
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")  # a member id or a sampler name


class SourceError(ValueError):
    """A partner source that cannot be parsed or loaded; the message names the source and the problem."""


@dataclasses.dataclass(frozen=True)
class PartnerSource:
    kind: str        # population | vae | scripted | human
    path: str = ""   # population, vae: the artifact directory
    which: str = ""  # population: member id or selection ("": the caller's default); vae: sampler; scripted: action

    @classmethod
    def parse(cls, spec: str, bare: Optional[str] = None) -> "PartnerSource":
        """`bare` is the kind a spec without a KIND: prefix has (the CLI's `gamma eval --a DIR`); else such a spec
        is an error."""
        if spec == HUMAN:
            return cls(HUMAN)
        kind, _, rest = spec.partition(":")
        if kind not in KINDS:
            if bare is None:
                raise SourceError(f"partner source {spec!r}: unknown kind {kind!r}; use population:DIR[:WHICH], "
                                  f"zoo:LAYOUT/METHOD, vae:DIR[:SAMPLER], scripted:random|ACTION or {HUMAN!r}")
            kind, rest = bare, spec
        if kind == HUMAN or not rest:
            raise SourceError(f"partner source {spec!r}: expected {kind}:" + {
                "population": "DIR[:WHICH]", "zoo": "LAYOUT/METHOD", "vae": "DIR[:SAMPLER]",
                "scripted": "random|ACTION", HUMAN: ""}[kind])
        if kind == "zoo":
            try:
                zoo_path(rest)  # ships, or the error lists what does
            except ZooError as err:
                raise SourceError(f"partner source {spec!r}: {err}") from None
        if kind in ("scripted", "zoo"):  # a name, not a path
            return cls(kind, "", rest)
        path, which = rest, ""
        if ":" in rest and not Path(rest).exists():
            path, _, which = rest.rpartition(":")
            if not _NAME.match(which):
                raise SourceError(f"partner source {spec!r}: bad member id or sampler {which!r}")
        if not path:
            raise SourceError(f"partner source {spec!r}: no directory")
        return cls(kind, path, which or ("prior" if kind == "vae" else ""))

    def __str__(self) -> str:
        if self.kind == HUMAN:
            return HUMAN
        if self.kind in ("scripted", "zoo"):
            return f"{self.kind}:{self.which}"
        return f"{self.kind}:{self.path}" + (f":{self.which}" if self.which else "")

    @property
    def scripted_action(self) -> Optional[int]:
        """A scripted source's constant action (None: uniformly random)."""
        if self.which == "random":
            return None
        names = {n.lower(): i for i, n in enumerate(ACTION_NAMES)}
        if self.which.lower() not in names:
            raise SourceError(f"partner source {self}: scripted agents are random or one of {', '.join(ACTION_NAMES)}")
        return names[self.which.lower()]

    def load(self, default: str = "train", temperature: float = 1.0) -> "Loaded":
        """The source as a Partner. `default` is the population members taken when the source names none."""
        try:
            if self.kind in ("population", "zoo"):
                pop = load_population(zoo_path(self.which) if self.kind == "zoo" else Path(self.path))
                which = "all" if self.kind == "zoo" else self.which or default
                partner, params = population_partner(pop, which)
                ids = tuple(pop.members[i].id for i in pop.indices(which))
                return Loaded(self, partner, params, ids, pop.layout, pop.dynamics, pop.horizon,
                              {"method": pop.method, "members": list(ids)}, pop)
            if self.kind == "vae":
                vae = load_vae(Path(self.path))
                partner, params = vae_agent(vae, (self.which,), temperature)
                return Loaded(self, partner, params, (self.which,), vae.layout, vae.dynamics, vae.horizon,
                              {"method": "vae", "sampler": self.which})
        except (CheckpointError, ValueError) as err:
            raise SourceError(f"partner source {self}: {err}") from None
        if self.kind == "scripted":
            action = self.scripted_action
            partner = random_partner() if action is None else constant_partner(action)
            return Loaded(self, partner, jnp.zeros((1, 1)), (self.which,), None, None, None, {"method": "scripted"})
        raise SourceError("a human partner is not loaded as an agent")


@dataclasses.dataclass(frozen=True)
class Loaded:
    source: PartnerSource
    partner: Partner
    params: object                   # stacked over identities, as Partner.select expects
    identities: tuple[str, ...]      # the names of the identities, in index order
    layout: Optional[str]            # the game it was trained on; None: any (scripted)
    dynamics: Optional[str]
    horizon: Optional[int]
    info: dict                       # what the source is (method, members or sampler), for manifests
    population: Optional[Population] = None

    @property
    def agent(self) -> Agent:
        return Agent(self.partner, self.params)

    def check_layout(self, layout: str) -> None:
        if self.layout is not None and self.layout != layout:
            raise SourceError(f"{self.source}: partners of {self.layout}, not of {layout}")


def population_partner(pop: Population, which: str = "all", params=None) -> tuple[Partner, object]:
    """(Partner, params) of a population's chosen members; `params` replaces the final params (a snapshot, for
    learning curves). A z-conditioned Cooperator also gets the encoder of the VAE it infers its partner's z with."""
    if pop.context is None:
        return pop.partner(which, params=params)
    path = Path(pop.context["vae"])
    vae = _context_vae(path, (path / "manifest.json").stat().st_mtime_ns)
    members = pop.select(which, params)
    return (zcond_partner(pop.net, len(pop.indices(which)), online_encoder(vae.net)),
            {"policy": members, "context": vae.params["encoder"]})


@functools.lru_cache(maxsize=8)
def _context_vae(path: Path, written: int):
    # read once per version of the file: learning curves ask for the partner at every snapshot
    return load_vae(path)

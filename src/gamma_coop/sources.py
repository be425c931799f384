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

`gamma eval` also takes a bare `DIR[:WHICH]` for `population:DIR[:WHICH]`. `load(spec)` (or
`PartnerSource.parse(spec).load()`) gives an `Agent`: the Partner, its params (stacked over identities), the
identities' names and the game it was trained on.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from pathlib import Path
from typing import Optional

import jax.numpy as jnp

from gamma_coop.artifacts import CheckpointError, read_manifest
from gamma_coop.generative.partner import vae_agent
from gamma_coop.generative.vae import load_vae
from gamma_coop.overcooked import ACTION_NAMES
from gamma_coop.partners.agent import Agent
from gamma_coop.partners.base import constant_partner, random_partner
from gamma_coop.partners.population import Population, load_population
from gamma_coop.partners.zcond import online_encoder, zcond_partner
from gamma_coop.zoo import ZooError, zoo_path

KINDS = ("population", "zoo", "vae", "scripted", "human")
HUMAN = "human"
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")  # a member id or a sampler name


class SourceError(ValueError):
    """A partner source that cannot be parsed or loaded: `source` and `problem`, named in the message as a
    partner source (the study names them as an agent source, `study.agents`)."""

    def __init__(self, source, problem: str):
        self.source, self.problem = str(source), problem
        super().__init__(f"partner source {self.source!r}: {problem}")


@dataclasses.dataclass(frozen=True)
class PartnerSource:
    kind: str        # population | vae | scripted | human
    path: str = ""   # population, zoo, vae: the artifact directory
    which: str = ""  # population: member id or selection ("": the caller's default); zoo: LAYOUT/METHOD; vae:
                     # sampler; scripted: action

    @classmethod
    def parse(cls, spec: str, bare: Optional[str] = None) -> "PartnerSource":
        """`bare` is the kind a spec without a KIND: prefix has (the CLI's `gamma eval --a DIR`); else such a spec
        is an error."""
        if spec == HUMAN:
            return cls(HUMAN)
        kind, _, rest = spec.partition(":")
        if kind not in KINDS:
            if bare is None:
                raise SourceError(spec, f"unknown kind {kind!r}; use population:DIR[:WHICH], "
                                  f"zoo:LAYOUT/METHOD, vae:DIR[:SAMPLER], scripted:random|ACTION or {HUMAN!r}")
            kind, rest = bare, spec
        if kind == HUMAN or not rest:
            raise SourceError(spec, f"expected {kind}:" + {
                "population": "DIR[:WHICH]", "zoo": "LAYOUT/METHOD", "vae": "DIR[:SAMPLER]",
                "scripted": "random|ACTION", HUMAN: ""}[kind])
        if kind == "zoo":
            try:
                return cls(kind, str(zoo_path(rest)), rest)  # ships, or the error lists what does
            except ZooError as err:
                raise SourceError(spec, str(err)) from None
        if kind == "scripted":  # a name, not a path
            return cls(kind, "", rest)
        path, which = rest, ""
        if ":" in rest and not Path(rest).exists():
            path, _, which = rest.rpartition(":")
            if not _NAME.match(which):
                raise SourceError(spec, f"bad member id or sampler {which!r}")
        if not path:
            raise SourceError(spec, "no directory")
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
            raise SourceError(self, f"scripted agents are random or one of {', '.join(ACTION_NAMES)}")
        return names[self.which.lower()]

    def load(self, default: str = "train", temperature: float = 1.0) -> Agent:
        """The source as an Agent. `default` is the population members taken when the source names none."""
        if self.kind == HUMAN:
            raise SourceError(self, "a human partner is not loaded as an agent")
        if self.kind == "scripted":
            action = self.scripted_action
            return Agent(random_partner() if action is None else constant_partner(action), jnp.zeros((1, 1)),
                         (self.which,), description={"method": "scripted"}, source=str(self))
        try:
            if self.kind == "vae":
                agent = vae_agent(load_vae(Path(self.path)), (self.which,), temperature)
            else:
                agent = population_agent(self.population(), "all" if self.kind == "zoo" else self.which or default)
        except (CheckpointError, ValueError) as err:
            raise SourceError(self, str(err)) from None
        return dataclasses.replace(agent, source=str(self))

    def trained_on(self) -> Optional[str]:
        """The layout a population, zoo or VAE source was trained on, read off its manifest (nothing else is
        loaded); None for scripted and human ones, which play any layout."""
        if self.kind in ("scripted", HUMAN):
            return None
        try:
            return read_manifest(Path(self.path), "VAE" if self.kind == "vae" else "population",
                                 lambda m: str(m["layout"]))[1]
        except CheckpointError as err:
            raise SourceError(self, str(err)) from None

    def population(self) -> Population:
        """The population a population: or zoo: source names (its artifact, not yet an Agent)."""
        if self.kind not in ("population", "zoo"):
            raise SourceError(self, "not a population directory (or zoo:LAYOUT/METHOD)")
        try:
            return load_population(Path(self.path))
        except CheckpointError as err:
            raise SourceError(self, str(err)) from None


def load(spec: str, default: str = "train", temperature: float = 1.0, bare: Optional[str] = None) -> Agent:
    """The Agent a partner source names, parsed and loaded once (see `PartnerSource.parse` and `.load`)."""
    return PartnerSource.parse(spec, bare).load(default, temperature)


def population_agent(pop: Population, which: str = "all", params=None) -> Agent:
    """A population's chosen members as an Agent (`Population.agent`); `params` replaces the final params (a
    snapshot, for learning curves). A z-conditioned Cooperator also gets the encoder of the VAE it infers its
    partner's z with."""
    if pop.context is None:
        return pop.agent(which, params=params)
    path = Path(pop.context["vae"])
    vae = _context_vae(path, (path / "manifest.json").stat().st_mtime_ns)
    partner = zcond_partner(pop.net, len(pop.indices(which)), online_encoder(vae.net))
    return pop.as_agent(partner, {"policy": pop.select(which, params), "context": vae.params["encoder"]}, which)


@functools.lru_cache(maxsize=8)
def _context_vae(path: Path, written: int):
    # read once per version of the file: learning curves ask for the partner at every snapshot
    return load_vae(path)

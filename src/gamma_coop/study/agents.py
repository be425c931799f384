"""Agent sources for the study: a source string -> a `StudyAgent` (a Partner, its params, the identities it draws
from). One loader per kind of artifact, registered by its prefix, so a new kind (a BC model, a Cooperator) is one
more function:

    population:DIR[:MEMBER]   members of a population directory (without MEMBER: one member drawn per game)
    scripted:random | scripted:stay | scripted:ACTION   uniformly random, or always one action (N S E W STAY INTERACT)
    human                     another participant (a human-human round); not loaded as a Partner

Paths must lie under the study's agent roots: `..` and absolute paths elsewhere are refused.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any, Callable, Optional

import jax.numpy as jnp

from gamma_coop.overcooked.env import ACTION_NAMES
from gamma_coop.partners import Partner, constant_partner, random_partner

HUMAN = "human"
_MEMBER_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class AgentSourceError(ValueError):
    """An agent source that cannot be used; the message names the source and the problem."""


@dataclasses.dataclass(frozen=True)
class StudyAgent:
    source: str
    partner: Partner
    params: Any                       # stacked over identities, as Partner.select expects
    identities: tuple[str, ...]       # the member ids a game draws from (one: always that member)
    layout: Optional[str] = None      # the layout it was trained on; None: any layout
    dynamics: Optional[str] = None


Loader = Callable[[str, Path, list[Path]], StudyAgent]  # (source, config folder, agent roots)
LOADERS: dict[str, Loader] = {}


def loader(kind: str):
    def register(fn: Loader) -> Loader:
        LOADERS[kind] = fn
        return fn
    return register


def _split(source: str) -> tuple[str, str]:
    kind, _, rest = source.partition(":")
    if source == HUMAN:
        return HUMAN, ""
    if kind not in LOADERS:
        raise AgentSourceError(f"agent source {source!r}: unknown kind {kind!r}; "
                               f"use one of {', '.join(sorted(LOADERS))} (KIND:...) or {HUMAN!r}")
    return kind, rest


def resolve_under_roots(source: str, path_text: str, base_dir: Path, roots: list[Path]) -> Path:
    """The artifact folder a source names (relative to the config's folder), which must lie inside one of
    `roots` once symlinks and `..` are resolved."""
    if not path_text:
        raise AgentSourceError(f"agent source {source!r}: no path")
    path = (base_dir / path_text).resolve()
    if any(path.is_relative_to(root) for root in roots):
        return path
    raise AgentSourceError(f"agent source {source!r}: {path_text!r} is outside the allowed agent roots "
                           f"({', '.join(str(r) for r in roots)})")


def check_source(source: str, base_dir: Path, roots: list[Path]) -> None:
    """Validate a source string without loading it (the config check): kind, names, paths inside the roots."""
    kind, rest = _split(source)
    if kind == "population":
        path_text, _, member = rest.partition(":")
        resolve_under_roots(source, path_text, base_dir, roots)
        if member and not _MEMBER_PATTERN.match(member):
            raise AgentSourceError(f"agent source {source!r}: bad member id {member!r}")
    elif kind == "scripted":
        _scripted_action(source, rest)


def is_human(source: str) -> bool:
    return source == HUMAN


def load_agent(source: str, base_dir: Path, roots: list[Path]) -> StudyAgent:
    kind, rest = _split(source)
    if kind == HUMAN:
        raise AgentSourceError("a human partner is not loaded as an agent")
    check_source(source, base_dir, roots)
    return LOADERS[kind](source, base_dir, roots)


def _scripted_action(source: str, name: str) -> Optional[int]:
    """None for random, else the constant action."""
    if name == "random":
        return None
    names = {n.lower(): i for i, n in enumerate(ACTION_NAMES)}
    if name.lower() not in names:
        raise AgentSourceError(f"agent source {source!r}: scripted agents are random, stay or one of "
                               f"{', '.join(ACTION_NAMES)}")
    return names[name.lower()]


@loader("scripted")
def _load_scripted(source: str, base_dir: Path, roots: list[Path]) -> StudyAgent:
    name = source.partition(":")[2]
    action = _scripted_action(source, name)
    partner = random_partner() if action is None else constant_partner(action)
    return StudyAgent(source, partner, jnp.zeros((1, 1)), (name,))


@loader("population")
def _load_population(source: str, base_dir: Path, roots: list[Path]) -> StudyAgent:
    from gamma_coop.populations.artifact import load_population
    from gamma_coop.rl.checkpoint import CheckpointError
    path_text, _, member = source.partition(":")[2].partition(":")
    path = resolve_under_roots(source, path_text, base_dir, roots)
    try:
        population = load_population(path)
    except CheckpointError as err:
        raise AgentSourceError(f"agent source {source!r}: {err}") from None
    partner, params = population.partner("all")
    ids = tuple(m.id for m in population.members)
    if member:
        if member not in ids:
            raise AgentSourceError(f"agent source {source!r}: no member {member!r}; members are {', '.join(ids)}")
        params = partner.select(params, jnp.asarray([ids.index(member)]))  # keeps the identity axis, length 1
        ids = (member,)
    return StudyAgent(source, partner, params, ids, population.layout, population.dynamics)

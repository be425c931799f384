"""Agent sources for the study: a partner source (`gamma_coop.sources`: population:DIR[:MEMBER],
vae:DIR[:SAMPLER], scripted:random | scripted:ACTION, or human for another participant) -> a `StudyAgent` (a
Partner, its params, the identities it draws from; without a member, one of all the population's members is
drawn per game).

Paths must lie under the study's agent roots: `..` and absolute paths elsewhere are refused.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Optional

from gamma_coop.partners import Partner
from gamma_coop.sources import HUMAN, PartnerSource, SourceError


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


def is_human(source: str) -> bool:
    return source == HUMAN


def resolve_under_roots(source: str, path_text: str, base_dir: Path, roots: list[Path]) -> Path:
    """The artifact folder a source names (relative to the config's folder), which must lie inside one of
    `roots` once symlinks and `..` are resolved."""
    path = (base_dir / path_text).resolve()
    if any(path.is_relative_to(root) for root in roots):
        return path
    raise AgentSourceError(f"agent source {source!r}: {path_text!r} is outside the allowed agent roots "
                           f"({', '.join(str(r) for r in roots)})")


def check_source(source: str, base_dir: Path, roots: list[Path]) -> PartnerSource:
    """Validate a source string without loading it (the config check): kind, names, paths inside the roots.
    Returns it parsed, its path resolved."""
    try:
        parsed = PartnerSource.parse(source)
        if parsed.kind == "scripted":
            parsed.scripted_action  # noqa: B018 (raises for an unknown action)
    except SourceError as err:
        raise AgentSourceError(str(err).replace("partner source", "agent source", 1)) from None
    if parsed.path:
        parsed = dataclasses.replace(parsed, path=str(resolve_under_roots(source, parsed.path, base_dir, roots)))
    return parsed


def load_agent(source: str, base_dir: Path, roots: list[Path]) -> StudyAgent:
    parsed = check_source(source, base_dir, roots)
    if parsed.kind == HUMAN:
        raise AgentSourceError("a human partner is not loaded as an agent")
    try:
        loaded = parsed.load(default="all")
    except SourceError as err:
        raise AgentSourceError(f"agent source {source!r}: {str(err).partition(': ')[2]}") from None
    return StudyAgent(source, loaded.partner, loaded.params, loaded.identities, loaded.layout, loaded.dynamics)

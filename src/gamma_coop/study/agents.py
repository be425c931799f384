"""Agent sources for the study: a partner source (`gamma_coop.sources`: population:DIR[:MEMBER], zoo:LAYOUT/METHOD,
vae:DIR[:SAMPLER], scripted:random | scripted:ACTION, or human for another participant) -> an `Agent` (without a
member, one of all the population's members is drawn per game).

Paths must lie under the study's agent roots: `..` and absolute paths elsewhere are refused.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from gamma_coop.partners import Agent
from gamma_coop.sources import HUMAN, PartnerSource, SourceError


class AgentSourceError(ValueError):
    """An agent source that cannot be used; the message names the source and the problem."""

    def __init__(self, source: str, problem: str):
        super().__init__(f"agent source {source!r}: {problem}")

    @classmethod
    def of(cls, err: SourceError) -> "AgentSourceError":
        return cls(err.source, err.problem)


def is_human(source: str) -> bool:
    return source == HUMAN


def resolve_under_roots(source: str, path_text: str, base_dir: Path, roots: list[Path]) -> Path:
    """The artifact folder a source names (relative to the config's folder), which must lie inside one of
    `roots` once symlinks and `..` are resolved."""
    path = (base_dir / path_text).resolve()
    if any(path.is_relative_to(root) for root in roots):
        return path
    raise AgentSourceError(source, f"{path_text!r} is outside the allowed agent roots "
                                   f"({', '.join(str(r) for r in roots)})")


def check_source(source: str, base_dir: Path, roots: list[Path]) -> PartnerSource:
    """Validate a source string without loading it (the config check): kind, names, paths inside the roots (a
    zoo agent ships with the package). Returns it parsed, its path resolved."""
    try:
        parsed = PartnerSource.parse(source)
        if parsed.kind == "scripted":
            parsed.scripted_action  # noqa: B018 (raises for an unknown action)
    except SourceError as err:
        raise AgentSourceError.of(err) from None
    if parsed.path and parsed.kind != "zoo":
        parsed = dataclasses.replace(parsed, path=str(resolve_under_roots(source, parsed.path, base_dir, roots)))
    return parsed


def load_agent(parsed: PartnerSource, source: str) -> Agent:
    """The Agent of a config's source, as `check_source` parsed it (named as the config writes it)."""
    try:
        return dataclasses.replace(parsed.load(default="all"), source=source)
    except SourceError as err:
        raise AgentSourceError(source, err.problem) from None

"""The study protocol, written as TOML and validated on load (pydantic: unknown keys and wrong types are errors).

    [study]
    title = "Cooking together"
    database = "sqlite:///study.db"   # any SQLAlchemy URL; a relative SQLite path is relative to this file
    agent_roots = ["runs"]            # agent artifacts must lie under these folders (relative to this file)

    [[agents]]
    name = "fcp"
    source = "population:runs/fcp_cr:s0-final"   # or "scripted:random", "scripted:stay", "human"

    [rounds]
    layouts = ["counter_circuit_o_1order"]
    agents = ["fcp", "random"]        # default: every agent

Optional tables: [consent], [instructions], [practice], [attention], [final] (see `examples/study.toml`).
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}$")


class StudyConfigError(ValueError):
    """A config that cannot be used; the message names the file, the key and the problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StudySettings(_Strict):
    title: str = "Overcooked with an AI partner"
    database: str = "sqlite:///study.db"
    seed: int = 0
    tick_ms: int = Field(150, ge=20, le=2000)
    horizon: int = Field(400, ge=1, le=10_000)
    countdown_s: float = Field(3.0, ge=0, le=30)
    human_seat: Union[Literal[0, 1], Literal["alternate"]] = 0
    agent_roots: list[str] = ["runs"]
    completion_code: str = ""          # empty: a random code per participant
    open_enrollment: bool = True       # /join creates participants; otherwise only admin invites
    pair_timeout_s: float = Field(120.0, gt=0)   # human-human rounds: wait this long for a partner
    abandon_after_s: float = Field(10.0, gt=0)   # a game nobody is connected to for this long ends, incomplete
    max_messages_per_s: float = Field(30.0, gt=0)  # per session, all its sockets together
    max_sockets_per_session: int = Field(4, ge=1)  # open websockets of one session (tabs, reconnects)
    # a round in which a human seat had no browser connected for more than this share of its steps is not complete
    # (those steps are the server's STAYs, not the person's): it ends there and starts again, and moves nobody on
    max_absent_share: float = Field(0.25, ge=0, le=1)
    ping_interval_s: float = Field(1.0, gt=0, le=60)  # websocket pings: a socket whose network is gone (no close)
    ping_timeout_s: float = Field(2.0, gt=0, le=60)   # is closed this long after an unanswered ping
    # the HTTP front door (study.frontdoor): request line + headers size and time, open connections, live games
    max_header_kb: int = Field(16, ge=1, le=1024)
    header_timeout_s: float = Field(10.0, gt=0, le=300)
    max_connections: int = Field(400, ge=2)   # websockets included: two per live game leaves room
    max_live_games: int = Field(100, ge=1)   # past it new rounds (and new participants) are told to come back later


class AgentSpec(_Strict):
    name: str
    source: str

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        if not NAME_PATTERN.match(v):
            raise ValueError(f"agent name {v!r}: use 1-40 letters, digits, '_', '-', '.'")
        return v


class Rounds(_Strict):
    layouts: list[str] = Field(min_length=1)
    agents: Optional[list[str]] = None
    layouts_per_participant: Literal["all", "one"] = "all"  # "one": layouts assigned in turn to participants
    survey: bool = True


class Page(_Strict):
    title: str
    text: str


class Practice(_Strict):
    layout: str
    agent: str
    horizon: Optional[int] = Field(None, ge=1, le=10_000)


class Attention(_Strict):
    after_round: int = Field(1, ge=1)
    question: str = "To show that you read the questions, please choose \"Disagree\" here."
    answer: int = Field(2, ge=1, le=5)   # on the 5-point agree scale


class Final(_Strict):
    questions: list[str] = Field(min_length=1)


class StudyConfig(_Strict):
    study: StudySettings = StudySettings()
    agents: list[AgentSpec] = Field(min_length=1)
    rounds: Rounds
    consent: Optional[Page] = None
    instructions: Optional[Page] = None
    practice: Optional[Practice] = None
    attention: Optional[Attention] = None
    final: Optional[Final] = None
    base_dir: Path = Path(".")          # the config file's folder (set by load_config)
    _parsed: dict = PrivateAttr(default_factory=dict)  # agent name -> its source, parsed once by parse_config

    @model_validator(mode="after")
    def _references(self):
        names = [a.name for a in self.agents]
        if len(set(names)) != len(names):
            raise ValueError(f"agent names must be unique: {names}")
        for name in (self.rounds.agents or []) + ([self.practice.agent] if self.practice else []):
            if name not in names:
                raise ValueError(f"unknown agent {name!r}; the [[agents]] are {', '.join(names)}")
        if self.attention and self.attention.after_round > len(self.round_agents) * self.rounds_layout_count:
            raise ValueError(f"[attention] after_round = {self.attention.after_round}, but a participant plays "
                             f"only {len(self.round_agents) * self.rounds_layout_count} rounds")
        return self

    @property
    def round_agents(self) -> list[str]:
        return self.rounds.agents or [a.name for a in self.agents]

    @property
    def rounds_layout_count(self) -> int:
        return len(self.rounds.layouts) if self.rounds.layouts_per_participant == "all" else 1

    def agent(self, name: str) -> AgentSpec:
        return next(a for a in self.agents if a.name == name)

    def parsed_source(self, name: str):
        """An agent's source as parse_config checked it (a PartnerSource, its path resolved under the roots)."""
        return self._parsed[name]

    @property
    def layouts(self) -> list[str]:
        """Every layout a game of this study can be played on."""
        return sorted(set(self.rounds.layouts) | ({self.practice.layout} if self.practice else set()))

    @property
    def database_url(self) -> str:
        url = self.study.database
        prefix = "sqlite:///"
        if url.startswith(prefix) and url[len(prefix):] not in ("", ":memory:") \
                and not Path(url[len(prefix):]).is_absolute():
            return prefix + str((self.base_dir / url[len(prefix):]).resolve())
        return url

    @property
    def agent_root_paths(self) -> list[Path]:
        return [(self.base_dir / root).resolve() for root in self.study.agent_roots]


def parse_config(data: dict, base_dir: Path = Path("."), source: str = "<config>",
                 checked: Optional[dict] = None) -> StudyConfig:
    """A validated StudyConfig from a parsed TOML dict; layouts and agent sources are checked too. `checked`: agent
    name -> its source as `check_source` already parsed it with this config's roots (gamma play's), kept as is."""
    from gamma_coop.overcooked.layouts import check_layout
    from gamma_coop.study.agents import AgentSourceError, check_source
    try:
        config = StudyConfig(**data, base_dir=Path(base_dir).resolve())
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "config"
        more = f" (and {err.error_count() - 1} more problems)" if err.error_count() > 1 else ""
        raise StudyConfigError(f"{source}: {where}: {first['msg']}{more}") from None
    try:
        for layout in config.layouts:
            check_layout(layout)
        for agent in config.agents:
            config._parsed[agent.name] = (checked or {}).get(agent.name) or check_source(
                agent.source, config.base_dir, config.agent_root_paths)
    except (AgentSourceError, ValueError) as err:
        raise StudyConfigError(f"{source}: {err}") from None
    return config


def load_config(path: str | Path) -> StudyConfig:
    path = Path(path)
    if not path.is_file():
        raise StudyConfigError(f"{path}: no such config file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise StudyConfigError(f"{path}: not valid TOML ({err})") from None
    return parse_config(data, path.parent, str(path))

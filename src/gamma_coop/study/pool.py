"""The study's agents, loaded once, and the engine and compiled agent of every condition a game is played in,
compiled and run once before the server opens, so that no game waits for a compilation."""

from __future__ import annotations

from gamma_coop.overcooked.layouts import check_layout
from gamma_coop.partners import Agent
from gamma_coop.study import protocol
from gamma_coop.study.agents import is_human, load_agent
from gamma_coop.study.config import StudyConfig
from gamma_coop.study.game import CompiledAgent, Engine, engine_for


class AgentPool:
    """The loaded agents (by name) and their compiled steps (by agent and engine)."""

    def __init__(self, config: StudyConfig):
        self.config = config
        self.agents: dict[str, Agent] = {}
        self.compiled: dict[tuple, CompiledAgent] = {}

    def conditions(self) -> set[tuple[protocol.Condition, bool]]:
        """Every (condition, is practice) a game can be played in."""
        c = self.config
        layouts = [check_layout(layout) for layout in c.rounds.layouts]
        out = {(protocol.Condition(a, layout), False) for a in c.round_agents for layout in layouts}
        if c.practice:
            out.add((protocol.Condition(c.practice.agent, check_layout(c.practice.layout)), True))
        return out

    def prepare(self, progress=lambda message: None) -> None:
        """Load every agent, check it fits its layouts, and compile and run each agent's step and each env's step
        once."""
        c = self.config
        for spec in c.agents:
            if not is_human(spec.source):
                progress(f"loading agent {spec.name} ({spec.source})")
                self.agents[spec.name] = load_agent(c.parsed_source(spec.name), spec.source)
        for condition, practice in sorted(self.conditions(), key=lambda x: (x[0].layout, x[0].agent, x[1])):
            progress(f"compiling {condition.layout}" + ("" if is_human(c.agent(condition.agent).source)
                                                        else f" with {condition.agent}"))
            self.engine(condition, practice).warm_up()
            if condition.agent in self.agents:
                self.compiled_agent(condition, practice).warm_up()

    def engine(self, condition: protocol.Condition, practice: bool) -> Engine:
        agent = self.agents.get(condition.agent)
        if agent is not None and agent.layout is not None and agent.layout != condition.layout:
            raise ValueError(f"agent {condition.agent!r} ({agent.source}) was trained on {agent.layout}, "
                             f"not {condition.layout}")
        horizon = self.config.study.horizon
        if practice:
            horizon = self.config.practice.horizon or horizon
        return engine_for(condition.layout, agent.dynamics if agent else None, horizon)

    def compiled_agent(self, condition: protocol.Condition, practice: bool) -> CompiledAgent:
        engine = self.engine(condition, practice)
        key = (condition.agent, id(engine))
        if key not in self.compiled:
            self.compiled[key] = CompiledAgent(self.agents[condition.agent], engine)
        return self.compiled[key]

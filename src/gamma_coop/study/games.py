"""The live games: each one started when its participant's browser connects (a human-human round first waits in
the lobby for a partner), played as an asyncio task, recorded step by step, and ended complete, incomplete
(abandoned, cut off) or skipped (no partner came)."""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import secrets
import time
from dataclasses import dataclass, field
from typing import Awaitable, Optional

import jax
import numpy as np

from gamma_coop.study import protocol
from gamma_coop.study.agents import is_human
from gamma_coop.study.config import StudyConfig
from gamma_coop.study.errors import GameRefused
from gamma_coop.study.game import AgentSeat, Game
from gamma_coop.study.messages import Outbox
from gamma_coop.study.participants import participant_steps
from gamma_coop.study.pool import AgentPool
from gamma_coop.study.storage import (COMPLETE, INCOMPLETE, RUNNING, SKIPPED, Database, GameRecord, Participant,
                                      Recorder, state_to_json)

STUDY_FULL = "the study is full right now: please come back in a few minutes and reload this page"
# Game n ticks at phase frac(n x this) of the tick period: any number of consecutive games spread nearly evenly
GOLDEN_FRACTION = (5 ** 0.5 - 1) / 2


@dataclass
class LiveGame:
    game: Game
    participants: list[Optional[int]]            # participant id per seat (None: the agent)
    partner_kind: str                            # "agent" | "human"
    countdown_s: float
    outboxes: dict[int, set] = field(default_factory=lambda: {0: set(), 1: set()})
    last_connected: float = field(default_factory=time.monotonic)
    absent_steps: dict[int, int] = field(default_factory=lambda: {0: 0, 1: 0})  # per human seat
    task: Optional[asyncio.Task] = None

    def connected(self) -> bool:
        return any(self.outboxes[s] for s in self.game.human_seats)

    def absent_beyond(self, share: float) -> bool:
        """Whether a human seat was absent for more than `share` of the round's steps (the round cannot count)."""
        return any(self.absent_steps[s] > share * self.game.horizon for s in self.game.human_seats)

    def broadcast(self, message: dict) -> None:
        for boxes in self.outboxes.values():
            for box in boxes:
                box.put(message)

    def state_message(self) -> dict:
        game = self.game
        return {"type": "state", **game.engine.encode(game.view), "score": game.score,
                "left_s": round((game.horizon - game.t) * game.tick_s, 2)}

    def start_message(self, seat: int) -> dict:
        game = self.game
        return {"type": "start", "layout": game.engine.layout_message(), "seat": seat, "horizon": game.horizon,
                "tick_ms": round(game.tick_s * 1e3), "countdown_s": self.countdown_s if game.t == 0 else 0,
                "partner": self.partner_kind, "state": self.state_message()}


@dataclass
class _Waiting:
    participant: Participant
    step: int
    joined: asyncio.Future                       # the game, once a partner comes; cancelled when the wait ends
    skipped: bool = False                        # ... because no partner came (the round is recorded skipped)


class Games:
    """The live games (by participant id), the lobby of human-human rounds waiting for a partner (by layout), the
    recorder that writes them, the agents' worker threads, and the counts the status line reports."""

    def __init__(self, config: StudyConfig, db: Database, pool: AgentPool):
        self.config, self.db, self.pool = config, db, pool
        self.recorder: Optional[Recorder] = None
        self.executor = concurrent.futures.ThreadPoolExecutor(max_workers=4, thread_name_prefix="study-agent")
        self.live: dict[int, LiveGame] = {}            # by participant id
        # the last protocol step each participant has finished (a game complete or skipped), set on this event loop
        # the moment it ends, before the database commit that moves the participant on: a socket whose participant
        # was read before that commit cannot start the finished step's game again
        self.finished_step: dict[int, int] = {}
        self.lobby: dict[str, _Waiting] = {}           # human-human rounds waiting for a partner, by layout
        self.tick_intervals_ms: collections.deque = collections.deque(maxlen=20_000)
        self.counts = collections.Counter()

    def start(self) -> None:
        self.recorder = Recorder(self.db)

    def live_games(self) -> int:
        return len({id(g) for g in self.live.values()})

    def full(self) -> bool:
        """As many games live as the study allows (`max_live_games`): a new round waits until one ends."""
        return self.live_games() >= self.config.study.max_live_games

    async def shutdown(self) -> None:
        """Stop every game (recorded as incomplete), refuse the waiting, write what is queued, stop the threads."""
        for live in list(self.live.values()):
            live.game.stop()
        await asyncio.gather(*[live.task for live in self.live.values() if live.task], return_exceptions=True)
        for waiting in self.lobby.values():
            waiting.joined.cancel()
        if self.recorder:
            await asyncio.to_thread(self.recorder.close)
        self.executor.shutdown(wait=True)

    async def attach(self, participant: Participant, outbox: Outbox) -> tuple[LiveGame, int]:
        """The participant's live game and seat, joined or started (a human-human round waits for a partner)."""
        live = self.live.get(participant.id)
        if live is None:
            if self.finished_step.get(participant.id, -1) >= participant.step:
                raise GameRefused("this round is over; reload the page to go on")
            if self.full():
                raise GameRefused(STUDY_FULL)
            step = participant_steps(self.config, participant)[participant.step]
            if not step.is_game:
                raise GameRefused(f"the current page is a {step.kind}, not a game")
            if is_human(self.config.agent(step.condition.agent).source):
                live = await self._pair(participant, step, outbox)
            else:
                live = self._start_game(step, [participant, None], [participant.step])
        seat = live.participants.index(participant.id)
        live.outboxes[seat].add(outbox)
        outbox.put(live.start_message(seat))
        return live, seat

    async def attach_or_refuse(self, participant: Participant, outbox: Outbox) -> Optional[tuple[LiveGame, int]]:
        """`attach`, or None after telling the browser why there is no game for it."""
        try:
            return await self.attach(participant, outbox)
        except GameRefused as err:
            outbox.put({"type": "error", "error": str(err)})
            outbox.put({"type": "end", "status": "refused", "score": 0.0})
            return None

    async def _pair(self, participant: Participant, step: protocol.Step, outbox: Outbox) -> LiveGame:
        layout = step.condition.layout
        waiting = self.lobby.get(layout)
        if waiting is not None and waiting.participant.id == participant.id:
            return await self._wait_beside(waiting, step, outbox)
        if waiting is not None and not waiting.joined.done():
            del self.lobby[layout]
            live = self._start_game(step, [waiting.participant, participant], [waiting.step, participant.step])
            waiting.joined.set_result(live)
            return live
        mine = _Waiting(participant, participant.step, asyncio.get_running_loop().create_future())
        self.lobby[layout] = mine
        outbox.put({"type": "wait"})
        try:
            return await asyncio.wait_for(asyncio.shield(mine.joined), self.config.study.pair_timeout_s)
        except asyncio.TimeoutError:
            mine.skipped = True
            await self._skip_round(participant, step)
            raise GameRefused("no partner arrived in time; this round is skipped") from None
        finally:
            if self.lobby.get(layout) is mine:
                del self.lobby[layout]
            if not mine.joined.done():
                mine.joined.cancel()  # tells the participant's other tabs waiting beside this one

    async def _wait_beside(self, waiting: _Waiting, step: protocol.Step, outbox: Outbox) -> LiveGame:
        """The same participant in a second tab: wait for the same partner. Only the first wait times out and
        records the skip, once; this one ends with it, or waits on alone if the first tab was closed."""
        outbox.put({"type": "wait"})
        try:
            return await asyncio.shield(waiting.joined)
        except asyncio.CancelledError:
            if not waiting.joined.cancelled():
                raise                   # this socket closed
            if waiting.skipped:
                raise GameRefused("no partner arrived in time; this round is skipped") from None
        return await self._pair(waiting.participant, step, outbox)

    async def _skip_round(self, participant: Participant, step: protocol.Step) -> None:
        """A human-human round without a partner: recorded as skipped, and its survey skipped too."""
        row = self._game_record(step, participant.step, [participant, None], self.pool.engine(step.condition, False),
                                agent_seat=None)
        self.recorder.add_game(row)
        self.finished_step[participant.id] = participant.step
        jump = 2 if self.config.rounds.survey else 1
        done = self.recorder.finish_game(row.id, SKIPPED, 0.0, advance=[self._advance(participant, participant.step,
                                                                                      jump)])
        await asyncio.wrap_future(done)
        self.counts["skipped"] += 1

    def _game_record(self, step, step_index, seats, engine, agent_seat) -> GameRecord:
        agent = step.condition.agent
        return GameRecord(id=secrets.token_hex(8), participant0_id=seats[0].id if seats[0] else None,
                          participant1_id=seats[1].id if seats[1] else None,
                          kind="practice" if step.kind == "practice" else "game", round=step.round, step=step_index,
                          layout=engine.env.layout.name, dynamics=engine.env.dynamics, horizon=engine.env.horizon,
                          tick_ms=self.config.study.tick_ms, agent=None if agent_seat is None else agent,
                          agent_source=None if agent_seat is None else self.config.agent(agent).source,
                          agent_seat=agent_seat, start_state=state_to_json(engine.env.initial_state()),
                          status=RUNNING)

    def _start_game(self, step: protocol.Step, seats: list, steps: list[int]) -> LiveGame:
        """A new game. `seats`: the human participants (None: the agent, whose seat is chosen here); `steps`: the
        protocol step each human plays it for."""
        c = self.config
        practice = step.kind == "practice"
        engine = self.pool.engine(step.condition, practice)
        human = seats[0]
        agent_seat = None
        if None in seats:
            number = human.id - 1
            human_seat = c.study.human_seat if c.study.human_seat != "alternate" else (number + (step.round or 0)) % 2
            agent_seat = 1 - human_seat
            seats = [human, None] if human_seat == 0 else [None, human]
        row = self._game_record(step, steps[0], seats, engine, agent_seat)
        agent_seats: list[Optional[AgentSeat]] = [None, None]
        if agent_seat is not None:
            agent = self.pool.agents[step.condition.agent]
            rng = np.random.default_rng([c.study.seed, human.id, steps[0], self.counts["games"]])
            identity = int(rng.integers(len(agent.identities)))
            row.agent_identity = agent.identities[identity]
            agent_seats[agent_seat] = AgentSeat(self.pool.compiled_agent(step.condition, practice), identity,
                                                agent_seat, jax.random.PRNGKey(int(rng.integers(2 ** 31))),
                                                self.executor)
        tick_s = c.study.tick_ms / 1e3
        phase_s = (self.counts["games"] * GOLDEN_FRACTION) % 1.0 * tick_s  # the n-th game's phase: evenly spread
        self.counts["games"] += 1
        self.recorder.add_game(row)
        game = Game(row.id, engine, agent_seats, engine.env.initial_state(), tick_s,
                    on_step=lambda game, actions, reward: self._record_step(live, actions, reward), phase_s=phase_s)
        participants = [p.id if p else None for p in seats]
        live = LiveGame(game, participants, "agent" if agent_seat is not None else "human", c.study.countdown_s)
        humans = [self._advance(p, s, 1) for p, s in zip([p for p in seats if p is not None], steps)]
        for pid, *_ in humans:
            self.live[pid] = live
        live.task = asyncio.get_running_loop().create_task(self._play(live, humans))
        return live

    def _record_step(self, live: LiveGame, actions: tuple[int, int], reward: float) -> None:
        game = live.game
        at_ms = (game.tick_times[-1] - game.tick_times[0]) * 1e3
        absent = [s for s in game.human_seats if not live.outboxes[s]]
        for seat in absent:
            live.absent_steps[seat] += 1
        self.recorder.add_step(game.id, game.t - 1, actions, reward, at_ms, sum(1 << s for s in absent))
        if len(game.tick_times) > 1:
            self.tick_intervals_ms.append((game.tick_times[-1] - game.tick_times[-2]) * 1e3)

    def _advance(self, participant: Participant, step: int, jump: int) -> tuple[int, int, int, bool]:
        """(participant id, from step, to step, whether that is the last page): how a finished game moves one on."""
        pages = participant_steps(self.config, participant)
        return participant.id, step, step + jump, pages[min(step + jump, len(pages) - 1)].kind == "done"

    async def _play(self, live: LiveGame, humans: list[tuple[int, int, int, bool]]) -> None:
        """Play the game, then record how it ended. It is complete only when it reached its horizon with every human
        present for enough of it, and only once its last step and its end are committed: while the database
        refuses them, the players are told it is saving and the round waits."""
        game, abandon_after = live.game, self.config.study.abandon_after_s
        status = INCOMPLETE
        try:
            await self._wait_countdown(live)
            await game.run(after_tick=lambda g: self._after_tick(live, abandon_after))
        finally:
            absent = live.absent_beyond(self.config.study.max_absent_share)
            if game.done and not absent:
                status = COMPLETE
            advance = humans if status == COMPLETE else []
            for pid, step, *_ in advance:
                self.finished_step[pid] = step
            done = self.recorder.finish_game(game.id, status, game.score, game.agent_late_steps,
                                             game.rejected_messages, advance)
            try:
                await self._saved(live, done)
            except RuntimeError:  # never stored: the round was not finished, and can be played again
                for pid, step, *_ in advance:
                    if self.finished_step.get(pid) == step:
                        del self.finished_step[pid]
                status = INCOMPLETE
            finally:
                for pid, *_ in humans:
                    if self.live.get(pid) is live:
                        del self.live[pid]
                self.counts[status] += 1
                self.counts["agent_late_steps"] += game.agent_late_steps
                live.broadcast({"type": "end", "status": status, "score": game.score,
                                "reason": "absent" if absent else None})

    async def _saved(self, live: LiveGame, done: concurrent.futures.Future) -> None:
        """Wait for a commit, telling the players the game is saving while the database refuses it."""
        told = False
        while not done.done():
            if self.recorder.failing and not told:
                live.broadcast({"type": "saving"})
                told = True
            await asyncio.sleep(0.05)
        done.result()

    async def _while_database_fails(self, live: LiveGame) -> None:
        """The round pauses while the database refuses its steps (they wait in memory, in order), then goes on."""
        live.broadcast({"type": "saving"})
        while self.recorder.failing and not live.game.stopped:
            await asyncio.sleep(0.1)
            self._check_abandoned(live, self.config.study.abandon_after_s)
        live.broadcast({"type": "saved"})

    async def _wait_countdown(self, live: LiveGame) -> None:
        end = time.monotonic() + live.countdown_s
        while time.monotonic() < end and not live.game.stopped:
            await asyncio.sleep(min(0.05, max(0.0, end - time.monotonic())))
            self._check_abandoned(live, self.config.study.abandon_after_s)

    def _after_tick(self, live: LiveGame, abandon_after: float) -> Optional[Awaitable]:
        live.broadcast(live.state_message())
        self._check_abandoned(live, abandon_after)
        if live.absent_beyond(self.config.study.max_absent_share):
            live.game.stop()  # it can no longer count; the players start the round again
        elif self.recorder.failing:
            return self._while_database_fails(live)
        return None

    @staticmethod
    def _check_abandoned(live: LiveGame, abandon_after: float) -> None:
        now = time.monotonic()
        if live.connected():
            live.last_connected = now
        elif now - live.last_connected > abandon_after:
            live.game.stop()

    def reject(self, live: Optional[LiveGame], outbox: Outbox, reason: str) -> None:
        """A message refused: counted (in its game too) and the browser told why."""
        self.count_rejected(live)
        outbox.put({"type": "error", "error": reason})

    def count_rejected(self, live: Optional[LiveGame]) -> None:
        self.counts["rejected_messages"] += 1
        if live is not None:
            live.game.rejected_messages += 1

    def status_line(self) -> str:
        intervals = np.asarray(self.tick_intervals_ms)
        ticks = (f"tick p50 {np.percentile(intervals, 50):.1f} ms, p99 {np.percentile(intervals, 99):.1f} ms"
                 if len(intervals) else "no ticks yet")
        c = self.counts
        recorder = self.recorder
        writes = (f"; steps written {recorder.steps_written}"
                  + (f", database write failures {recorder.write_errors} (retried)" if recorder.write_errors else "")
                  + (", DATABASE REFUSING WRITES NOW" if recorder.failing else "")
                  + (f", BATCHES LOST {recorder.batches_lost}" if recorder.batches_lost else "")) if recorder else ""
        return (f"live games {self.live_games()}, waiting {len(self.lobby)}; "
                f"complete {c[COMPLETE]}, incomplete {c[INCOMPLETE]}, skipped {c['skipped']}; {ticks}; "
                f"agent late steps {c['agent_late_steps']}; rejected messages {c['rejected_messages']}{writes}")

"""The world's command inbox: one slot per agent for the current tick, filled from the bus.

Zenoh delivers commands on its own threads; :meth:`CommandInbox.offer` checks
each one (its key names a known agent, it decodes as a CommandMsg or a
NoCommandMsg, it is for the current tick, it is the agent's first answer for
that tick) and either fills the agent's slot or counts the drop. An agent that
answers without a command (its controller failed) has answered: the world
does not wait for it. The world thread waits in :meth:`wait` until
every slot is full, the deadline passes, or a stop is requested.

The slots are arrays (control (n, 2), phi (n,)), so that a host's batched answer
goes in as one slice and a tick whose every agent answered leaves as the arrays
themselves (:meth:`wait_answers`), with no object per agent on the way.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import numpy as np

from tether_bus import keys
from tether_bus.agentwire import NO_LIMIT, NoCommand, answer_of
from tether_bus.codec import checked_message, decode
from tether_bus.hostwire import commands_from, messages_from
from tether_core.controllers import Command
from tether_core.errors import WireError
from tether_schemas.wire import HostCommandMsg

MAX_KEY_IN_EVENT = 200


class CommandInbox:
    """Commands for one tick at a time, from agents' own keys only."""

    def __init__(self, run: str, agent_ids: tuple[str, ...],
                 hosts: dict[str, set[int]] | None = None,
                 message_limit: int = NO_LIMIT) -> None:
        self.run = run
        self.message_limit = message_limit  # network.max_message_bytes
        self.index = {a: k for k, a in enumerate(agent_ids)}
        self.hosts = hosts or {}  # per-host wire: host id -> its agents' indices
        self._cond = threading.Condition()
        self._tick = -1
        self._control = np.zeros((len(agent_ids), 2))  # the slots, one row per agent
        self._phi = np.zeros(len(agent_ids))
        self._got = np.zeros(len(agent_ids), dtype=bool)
        # Agents that answered the tick without a command: (reason, error).
        self._failed: dict[int, tuple[str, str]] = {}
        # The tick's neighbour messages (packed) with the commands taken, and why some of
        # the agents' messages were not sent.
        self._messages: dict[int, bytes] = {}
        self._message_errors: dict[int, str] = {}
        self._ignore: set[int] = set()
        self._dead: set[int] = set()  # agents whose liveliness token is gone
        self._revived: set[int] = set()  # tokens back, waited for again from the next tick
        # Agents whose command may still come this tick: the wait ends when it is empty
        # (kept up to date, not recomputed: an offer costs O(1) with 10,000 agents too).
        self._pending: set[int] = set()
        self._stop: str | None = None
        # (key, reason) -> count, since the last :meth:`take_drops`
        self._drops: Counter[tuple[str, str]] = Counter()
        self.dropped_total = 0

    def open(self, tick: int, ignore: set[int] | None = None) -> None:
        """Start collecting tick ``tick``'s commands; earlier ones become stale.

        Commands of the agents in ``ignore`` (lost to an injected fault) are dropped,
        and :meth:`wait` does not wait for them.
        """
        with self._cond:
            self._tick = tick
            self._got[:] = False
            self._failed = {}
            self._messages = {}
            self._message_errors = {}
            self._ignore = ignore or set()
            self._dead -= self._revived
            self._revived = set()
            self._pending = set(range(len(self.index))) - self._ignore - self._dead

    def offer(self, key: str, payload: bytes) -> None:
        """Take one sample from the bus (any thread)."""
        agent = keys.agent_of(self.run, key, "command")
        idx = self.index.get(agent) if agent is not None else None
        if idx is None:
            self._drop(key, "unknown_agent")
            return
        if self.hosts:  # per-host wire: an agent's commands come in its host's message only
            self._drop(key, "per_host_wire")
            return
        try:
            answer = answer_of(payload, self.message_limit)
        except WireError:
            self._drop(key, "malformed")
            return
        with self._cond:
            self._accept_locked(key, idx, answer)

    def offer_host(self, key: str, payload: bytes) -> None:
        """Take one host's batched commands (``--wire per-host``; any thread)."""
        host = keys.host_of(self.run, key, "command")
        group = self.hosts.get(host) if host is not None else None
        if group is None:
            self._drop(key, "unknown_host")
            return
        try:
            msg = decode(payload, HostCommandMsg)
            agents, control, phi = commands_from(msg)
            messages = messages_from(msg)
        except WireError:
            self._drop(key, "malformed")
            return
        rows = agents.tolist()
        if not set(rows) <= group:
            self._drop(key, "not_its_agent")
            return
        failed = [(f.agent, f.reason, f.error) for f in msg.failed]
        errors = {e.agent: e.error for e in msg.message_errors}
        if not ({k for k, _, _ in failed} | set(messages) | set(errors)) <= group:
            self._drop(key, "not_its_agent")
            return
        with self._cond:
            had = self._got[agents].copy() if msg.tick == self._tick else None
            if not self._take_block_locked(msg.tick, agents, rows, control, phi):
                for k, c, p in zip(rows, control.tolist(), phi.tolist(), strict=True):
                    self._accept_locked(key, k, Command(msg.tick, (c[0], c[1]), p))
            for k, reason, error in failed:
                self._accept_locked(key, k, (msg.tick, reason, error))
            if had is not None:  # the messages of the commands this message brought
                new = set(agents[~had & self._got[agents]].tolist())
                self._take_messages_locked({k: m for k, m in messages.items() if k in new},
                                           {k: e for k, e in errors.items() if k in new})

    def _take_block_locked(self, tick: int, agents: np.ndarray, rows: list[int],
                           control: np.ndarray, phi: np.ndarray) -> bool:
        """A host's commands (``rows``: ``agents`` as a list) in one slice, when every one
        of them is taken (the usual case); False, taking none, when any is to be dropped:
        then one by one, counted."""
        if tick != self._tick or not rows or self._got[agents].any():
            return False
        if len(set(rows)) != len(rows) or not self._ignore.isdisjoint(rows) or any(
                k in self._failed for k in rows):
            return False
        self._control[agents] = control
        self._phi[agents] = phi
        self._got[agents] = True
        self._pending.difference_update(rows)
        if not self._pending:
            self._cond.notify_all()
        return True

    def _accept_locked(self, key: str, idx: int, answer: Command | NoCommand) -> None:
        tick = answer.tick if isinstance(answer, Command) else answer[0]
        if tick != self._tick:
            reason = "stale_tick" if tick < self._tick else "future_tick"
            self._drop_locked(key, reason)
        elif idx in self._ignore:
            self._drop_locked(key, "fault_injected")
        elif self._got[idx] or idx in self._failed:
            self._drop_locked(key, "duplicate")
        else:
            if isinstance(answer, Command):
                self._control[idx] = answer.control
                self._phi[idx] = answer.phi
                self._got[idx] = True
                if answer.message is not None:
                    self._messages[idx] = answer.message
                if answer.message_error:
                    self._message_errors[idx] = answer.message_error
            else:
                self._failed[idx] = (answer[1], answer[2])
            self._pending.discard(idx)
            if not self._pending:
                self._cond.notify_all()

    def _take_messages_locked(self, messages: dict[int, bytes], errors: dict[int, str]) -> None:
        """A host's messages, for its agents whose command this tick was taken, each checked
        (an agent host of somebody else's may send anything)."""
        for k, packed in messages.items():
            try:
                self._messages[k] = checked_message(packed, self.message_limit)
            except ValueError as exc:
                self._message_errors[k] = str(exc)
        self._message_errors.update(errors)

    def messages(self) -> tuple[dict[int, bytes], dict[int, str]]:
        """The tick's messages by sender (packed), and why some agents' were not sent."""
        with self._cond:
            return dict(self._messages), dict(self._message_errors)

    def set_alive(self, agent: str, alive: bool) -> None:
        """An agent's token came or went: do not wait for a dead agent (any thread)."""
        idx = self.index.get(agent)
        if idx is None:
            return
        with self._cond:
            if alive:
                # Back from the next tick on: it missed this tick's reading.
                self._revived.add(idx)
            else:
                self._dead.add(idx)
                self._revived.discard(idx)
                self._pending.discard(idx)
            self._cond.notify_all()

    def dead(self) -> set[int]:
        with self._cond:
            return set(self._dead)

    def failed(self) -> dict[int, tuple[str, str]]:
        """This tick's agents that answered without a command: (reason, error)."""
        with self._cond:
            return dict(self._failed)

    def request_stop(self, reason: str) -> None:
        with self._cond:
            self._stop = reason
            self._cond.notify_all()

    @property
    def stop_reason(self) -> str | None:
        with self._cond:
            return self._stop

    def wait(self, timeout: float) -> dict[int, Command]:
        """The commands in hand when all came, the deadline passed, or a stop was asked."""
        with self._cond:
            self._wait_locked(timeout)
            return self._commands_locked()

    def wait_answers(self, timeout: float) -> dict[int, Command] | tuple[np.ndarray, np.ndarray]:
        """As :meth:`wait`; when every agent sent a command, the arrays (control (n, 2),
        phi (n,)) in agent order instead (the lock-step loop's fast path)."""
        with self._cond:
            self._wait_locked(timeout)
            if self._got.all():
                return self._control.copy(), self._phi.copy()
            return self._commands_locked()

    def _wait_locked(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not self._complete() and self._stop is None:
            left = end - time.monotonic()
            if left <= 0 or not self._cond.wait(left):
                break

    def _commands_locked(self) -> dict[int, Command]:
        rows = np.flatnonzero(self._got)
        return {k: Command(self._tick, (c[0], c[1]), p) for k, c, p in zip(
            rows.tolist(), self._control[rows].tolist(), self._phi[rows].tolist(),
            strict=True)}

    def _complete(self) -> bool:
        """Every agent that can answer has (lock held)."""
        return not self._pending

    def take_drops(self) -> list[tuple[str, str, int]]:
        """(key, reason, count) of the drops since the last call."""
        with self._cond:
            out = [(k[:MAX_KEY_IN_EVENT], r, n) for (k, r), n in sorted(self._drops.items())]
            self._drops.clear()
            return out

    def drop(self, key: str, reason: str) -> None:
        """Count a sample the world refused on another of its keys (world/control, events):
        it is reported with the dropped commands (any thread)."""
        self._drop(key, reason)

    def _drop(self, key: str, reason: str) -> None:
        with self._cond:
            self._drop_locked(key, reason)

    def _drop_locked(self, key: str, reason: str) -> None:
        self._drops[(key, reason)] += 1
        self.dropped_total += 1

"""The paper's two data-transfer modes (Sec. 3.2, Fig. 2) for N vectorised simulator envs.

``SequentialTransfer`` (Fig. 2a): at an env's epoch boundary draw its next layout, send it, wait for the field.

``PrefetchTransfer`` (Fig. 2b): each env holds two slots, current and next. At an env's epoch boundary the
simulator sends the layout for the epoch AFTER the coming one and receives the field computed for the one it sent
before (the coming one), so it starts flying at once; the wind side keeps the memory slot per
``(client_id, env_slot)`` and computes the next field while the simulator flies (``wind_server.service``). The first
call for an env primes it: a blocking solve for epoch 0 plus a priming prefetch of epoch 1. Every env is pinned to
one replica (its slot lives there); envs are spread round-robin over the live replicas.

Failure behaviour (never a silent hang; every wait is bounded by ``timeout_s`` per attempt):
- slow server: a reply slower than ``timeout_s`` is a timeout; in prefetch mode a field that is not ready yet is
  waited for (up to ``timeout_s``) and the wait is counted in ``wait_s_total`` like every blocked second.
- server restart / evicted slot: the replica answers ``no_slot``; the env falls back to a blocking solve of the
  layout it had sent (``stats["slot_lost"]``) and its next exchange continues normally (the replica stored the new
  layout when it answered).
- replica gone or timing out: the env does a blocking solve on another replica (the client retries over up to
  ``ClientConfig.max_attempts`` replicas) and is re-primed there (``stats["replica_lost"]``).
- no replica at all: ``fallback="raise"`` (the DEFAULT: a policy trained on free-stream wind while believing it has
  CFD wind is silently wrong, so training stops with a message saying how to start the server) or
  ``fallback="uniform"``: the free-stream field for that episode, counted in ``stats["uniform_fallbacks"]``.
- a model error reply (bad layout, model failure) is raised as ``WindServerError`` in both modes, never hidden.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

from protocol.client import PendingReply, SlotLostError, WindClient, WindUnavailableError
from protocol.layout import DEFAULT_GRID_N, Layout, WindCondition
from protocol.schemas import PrefetchAck, WindField, WindFieldReply

Draw = Callable[[int], tuple[Layout, WindCondition]]
Episode = tuple[Layout, WindCondition, WindField]
FALLBACKS = ("raise", "uniform")


@dataclass(frozen=True)
class TransferConfig:
    """model: wind model asked for ("surrogate" | "analytic" | "uniform" | "emulated" | "any"); include_p: also
    the pressure; n: grid cells per side; timeout_s: per request attempt (s); fallback: "raise" | "uniform"
    when no replica answers (see module docstring); outage_s: before that, ride out an outage: wait up to this
    long for a replica to (re)appear, polling with backoff ``outage_backoff_s`` (doubling up to 30 s), and retry
    on it (0: no waiting)."""

    model: str = "surrogate"
    include_p: bool = False
    n: int = DEFAULT_GRID_N
    timeout_s: float = 30.0
    fallback: str = "raise"
    outage_s: float = 0.0
    outage_backoff_s: float = 1.0

    def __post_init__(self) -> None:
        if self.fallback not in FALLBACKS:
            raise ValueError(f"TransferConfig.fallback {self.fallback!r} unknown; use one of {FALLBACKS}")
        if self.timeout_s <= 0:
            raise ValueError(f"TransferConfig.timeout_s must be > 0, got {self.timeout_s}")
        if self.outage_s < 0 or self.outage_backoff_s <= 0:
            raise ValueError(f"TransferConfig: need outage_s >= 0 and outage_backoff_s > 0, got {self.outage_s}, "
                             f"{self.outage_backoff_s}")


class WindTransfer:
    """Base of both modes: ``next_episodes(env_ids)`` at epoch boundaries, ``wait_s_total``, ``stats``, ``close``."""

    def __init__(self, client: WindClient, num_envs: int, draw: Draw, cfg: TransferConfig | None = None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.client, self.num_envs, self.draw, self.cfg = client, int(num_envs), draw, cfg or TransferConfig()
        self.wait_s_total = 0.0
        self.stats = {"episodes": 0, "blocking_solves": 0, "prefetch_hits": 0, "slot_lost": 0, "replica_lost": 0,
                      "uniform_fallbacks": 0}
        self._epoch = [0] * self.num_envs
        self._closed = False
        self.on_outage: Callable[[str], None] | None = None   # told what the transfer waits for (e.g. print)

    def _check_ids(self, env_ids: Sequence[int]) -> list[int]:
        if self._closed:
            raise RuntimeError("WindTransfer is closed")
        ids = [int(i) for i in env_ids]
        bad = [i for i in ids if not 0 <= i < self.num_envs]
        if bad or len(set(ids)) != len(ids):
            raise ValueError(f"env_ids {ids} must be distinct and in [0, {self.num_envs})")
        return ids

    def _solve(self, env: int, layout: Layout, wind: WindCondition, epoch: int) -> PendingReply | WindUnavailableError:
        """Send a blocking solve (round-robin replica); the error itself when no replica is alive to send to."""
        self.stats["blocking_solves"] += 1
        req = self.client.solve_request(layout, wind, self.cfg.model, self.cfg.include_p, self.cfg.n, env, epoch)
        try:
            return self.client.submit(req, timeout_s=self.cfg.timeout_s)
        except WindUnavailableError as e:
            return e

    def _field(self, pending: PendingReply | WindUnavailableError, layout: Layout, wind: WindCondition,
               env: int = 0, epoch: int = 0) -> WindField:
        """Wait for a blocking solve; ride out an outage (``outage_s``), then apply the fallback policy."""
        rep: WindFieldReply | PrefetchAck | None
        try:
            if isinstance(pending, WindUnavailableError):
                raise pending
            rep = pending.result()
        except WindUnavailableError as e:
            rep = self._ride_out(e, layout, wind, env, epoch)
            if rep is None:
                if self.cfg.fallback == "raise":
                    raise
                self.stats["uniform_fallbacks"] += 1
                return _uniform(wind, layout, self.cfg.n)
        assert isinstance(rep, WindFieldReply)
        return rep.to_field(wind)

    def _ride_out(self, first: WindUnavailableError, layout: Layout, wind: WindCondition, env: int, epoch: int,
                  ) -> WindFieldReply | None:
        """Wait (backoff) for any live replica and solve there, up to ``cfg.outage_s``; None when it never came."""
        if self.cfg.outage_s <= 0:
            return None
        t0 = time.monotonic()
        delay = self.cfg.outage_backoff_s
        err: Exception = first
        while time.monotonic() - t0 < self.cfg.outage_s:
            waited = time.monotonic() - t0
            self.stats["outage_waits"] = self.stats.get("outage_waits", 0) + 1
            if self.on_outage is not None:
                self.on_outage(f"wind: no replica answers ({str(err).splitlines()[0][:120]}); waited {waited:.0f} "
                               f"of {self.cfg.outage_s:.0f} s, retrying in {delay:.0f} s")
            try:
                self.client.wait_for_replicas(1, timeout_s=min(delay, max(0.1, self.cfg.outage_s - waited)))
                rep = self._solve(env, layout, wind, epoch)
                if isinstance(rep, WindUnavailableError):
                    raise rep
                out = rep.result()
                self.stats["outage_recovered"] = self.stats.get("outage_recovered", 0) + 1
                assert isinstance(out, WindFieldReply)
                return out
            except WindUnavailableError as e:
                err = e
                time.sleep(min(delay, max(0.0, self.cfg.outage_s - (time.monotonic() - t0))))
                delay = min(2.0 * delay, 30.0)
        return None

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        raise NotImplementedError

    def close(self) -> None:
        self._closed = True


def _uniform(wind: WindCondition, layout: Layout, n: int) -> WindField:
    f = WindField.uniform(wind, n, layout.district_size_m)
    return WindField(ux=f.ux, uy=f.uy, dx_m=f.dx_m, wind=wind, model="uniform-fallback")


class SequentialTransfer(WindTransfer):
    """Fig. 2a: draw, request, wait (all envs of the call in flight together)."""

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        ids = self._check_ids(env_ids)
        draws = [self.draw(i) for i in ids]
        t0 = time.perf_counter()
        try:
            pend = [self._solve(i, lay, w, self._epoch[i]) for i, (lay, w) in zip(ids, draws)]
            out = [(lay, w, self._field(p, lay, w, i, self._epoch[i])) for i, p, (lay, w) in zip(ids, pend, draws)]
        finally:
            self.wait_s_total += time.perf_counter() - t0
        for i in ids:
            self._epoch[i] += 1
        self.stats["episodes"] += len(ids)
        return out


class PrefetchTransfer(WindTransfer):
    """Fig. 2b with two slots per env (current, next); see the module docstring."""

    def __init__(self, client: WindClient, num_envs: int, draw: Draw, cfg: TransferConfig | None = None) -> None:
        super().__init__(client, num_envs, draw, cfg)
        self._next: list[tuple[Layout, WindCondition] | None] = [None] * self.num_envs  # sent, not yet flown
        self._replica: list[str | None] = [None] * self.num_envs

    def _prime(self, env: int, epoch: int, layout: Layout, wind: WindCondition) -> PendingReply | None:
        """Store the next layout on a (new) replica; None if no replica is alive (the env stays unprimed)."""
        try:
            self._replica[env] = rid = self.client.pick_replica(hint=env)
            return self.client.prefetch(rid, env_slot=env, epoch=epoch, collect_epoch=-1, layout=layout, wind=wind,
                                        model=self.cfg.model, include_p=self.cfg.include_p, n=self.cfg.n,
                                        timeout_s=self.cfg.timeout_s)
        except WindUnavailableError:
            self._replica[env] = None
            return None

    def next_episodes(self, env_ids: Sequence[int]) -> list[Episode]:
        ids = self._check_ids(env_ids)
        sends: list[tuple] = []  # (env, kind, current (layout, wind), pending, new next (layout, wind))
        primes: list[tuple[int, PendingReply | None]] = []
        for i in ids:
            k = self._epoch[i]  # epoch starting now
            cur = self._next[i] or self.draw(i)  # layout of epoch k (drawn now only on the first call)
            new = self.draw(i)  # layout of epoch k + 1
            if self._next[i] is None or self._replica[i] is None:  # not primed (first call, or replica lost)
                sends.append((i, "prime", cur, self._solve(i, cur[0], cur[1], k), new))
                primes.append((i, self._prime(i, k + 1, new[0], new[1])))
            else:
                rid = self._replica[i]
                assert rid is not None      # primed envs have a replica (checked above)
                p = self.client.prefetch(rid, env_slot=i, epoch=k + 1, collect_epoch=k, layout=new[0], wind=new[1],
                                         model=self.cfg.model, include_p=self.cfg.include_p, n=self.cfg.n,
                                         timeout_s=self.cfg.timeout_s)
                sends.append((i, "exchange", cur, p, new))
        out: list[Episode] = []
        t0 = time.perf_counter()
        try:
            for i, kind, (lay, w), p, new in sends:
                k = self._epoch[i]
                if kind == "prime":
                    f = self._field(p, lay, w, i, k)
                else:
                    try:
                        rep = p.result()
                        assert isinstance(rep, WindFieldReply)
                        f = rep.to_field(w)
                        self.stats["prefetch_hits"] += 1
                    except SlotLostError:  # the replica stored `new` while answering; only this epoch is lost
                        self.stats["slot_lost"] += 1
                        f = self._field(self._solve(i, lay, w, k), lay, w, i, k)
                    except WindUnavailableError:  # replica gone or too slow: solve elsewhere, re-prime
                        self.stats["replica_lost"] += 1
                        f = self._field(self._solve(i, lay, w, k), lay, w, i, k)
                        primes.append((i, self._prime(i, k + 1, new[0], new[1])))
                self._next[i] = new
                out.append((lay, w, f))
            for i, pr in primes:
                try:
                    if pr is not None:
                        pr.result()  # PrefetchAck
                except WindUnavailableError:
                    self._replica[i] = None  # primed nowhere: the next call solves it blocking and re-primes
        finally:
            self.wait_s_total += time.perf_counter() - t0
        for i in ids:
            self._epoch[i] += 1
        self.stats["episodes"] += len(ids)
        return out

"""The PPO update of one iteration on a second thread while the next rollout is collected (a throughput lever).

On this 2-core CPU the sequential loop keeps one core busy: the rollout (PyBullet, perception, the safety filter,
policy inference) and the update (LSTM back-propagation, compute-bound) take turns. ``OverlappedUpdate`` runs
them at once: a *behaviour* copy of the actor and critic (own weights, own ``RolloutStorage``) collects rollout
``k`` while the learner's ``PPO.update`` runs on rollout ``k - 1`` in a thread; after the rollout the thread is
joined, the behaviour copy takes the learner's new weights (and observation normalisers), the two storages swap,
and the next update starts. Torch releases the GIL inside its kernels and the rollout is mostly Python and
PyBullet, so the two share the interpreter with little contention (measured: wall ~ max(rollout, update)).

What changes for learning: rollout ``k`` is flown with the weights after update ``k - 2`` instead of ``k - 1``
(a policy lag of one update, as in asynchronous actor-learner PPO). PPO's ratio and clip are taken against the
stored log-probabilities of the policy that flew, so the objective stays the same; the data are one update
older. The first iteration of every ``train`` call acts with the newest weights (no lag), and every checkpoint
is written after the pending update has finished, so resume, export and evaluation see a finished state.

Use with ``torch.set_num_threads(1)``: each thread then runs its kernels on its own core.
"""

from __future__ import annotations

import threading
from typing import Any, Callable


class OverlappedUpdate:
    """Learner ``alg`` (rsl-rl ``PPO``) + a behaviour PPO for the rollout; ``start`` / ``finish`` the update."""

    def __init__(self, alg: Any, build_behaviour: Callable[[], Any]) -> None:
        """``build_behaviour()`` returns a PPO of the same configuration (only its actor, critic, storage and
        transition are used: it acts and records, it never updates)."""
        self.alg = alg
        self.behaviour = build_behaviour()
        self.behaviour.train_mode()
        self._thread: threading.Thread | None = None
        self._loss: dict[str, float] | None = None
        self._error: BaseException | None = None
        self._synced_once = False
        self.sync()

    @property
    def pending(self) -> bool:
        """An update is running (started and not yet joined)."""
        return self._thread is not None

    def sync(self) -> None:
        """Behaviour weights (and observation normalisers, and the Gaussian std) := the learner's. The first
        sync also carries the learner's LSTM states over, so that episodes in flight (e.g. after DAgger, whose
        rollouts used the learner) keep their memory."""
        if self.pending:
            raise RuntimeError("OverlappedUpdate.sync while an update is running; call finish() first")
        a, b = self.alg, self.behaviour
        b.actor.load_state_dict(a.actor.state_dict())
        b.critic.load_state_dict(a.critic.state_dict())
        if not self._synced_once:
            for src, dst in ((a.actor, b.actor), (a.critic, b.critic)):
                state = src.get_hidden_state()
                if state is not None:
                    dst.reset(hidden_state=tuple(s.clone() for s in state) if isinstance(state, tuple)
                              else state.clone())
            self._synced_once = True

    def start(self, learning_rate: float) -> None:
        """Hand the behaviour's filled storage (returns computed) to the learner and run ``update`` on a thread
        with ``learning_rate``."""
        if self.pending:
            raise RuntimeError("OverlappedUpdate.start while an update is running; call finish() first")
        a, b = self.alg, self.behaviour
        a.storage, b.storage = b.storage, a.storage
        a.learning_rate = learning_rate
        for group in a.optimizer.param_groups:
            group["lr"] = learning_rate
        self._error = None

        def run() -> None:
            try:
                self._loss = a.update()
            except BaseException as e:  # re-raised in the caller's thread by finish()
                self._error = e

        self._thread = threading.Thread(target=run, name="ppo-update", daemon=True)
        self._thread.start()

    def finish(self) -> None:
        """Wait for the running update (if any), re-raise its error, then sync the behaviour weights."""
        if self._thread is None:
            return
        self._thread.join()
        self._thread = None
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"the overlapped PPO update failed: {err!r}") from err
        self.sync()

    def pop_loss(self) -> dict[str, float]:
        """The loss dict of the last finished update not reported yet ({} if none)."""
        loss, self._loss = self._loss, None
        return loss or {}

"""Building the simulator for training/evaluation, and the link to the wind service (zenoh session, client,
maybe a wind-server subprocess we started).

``WindLink.open()``: connects to ``endpoint``; if a replica serving ``model`` answers health, it is used;
otherwise (``start_server``) ``python -m wind_server serve --model M --zenoh-listen endpoint`` is started, waited
for and kept running by ``trainer.wind_supervisor`` (restarted whenever it dies); ``close()`` stops only a server
this link started. ``source(prefetch)`` gives the sim's
``ProtocolWind`` over ``PrefetchTransfer`` (default) or ``SequentialTransfer``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocol.config import DEFAULT_ENDPOINT, ZenohSessionConfig
from trainer.wind_process import WindServerSpec, probe_health
from trainer.wind_supervisor import SupervisorConfig, WindSupervisor

if TYPE_CHECKING:   # the simulator and torch load only when an env is built
    from sim_server.config import TaskConfig
    from sim_server.vec_env import DistrictVecEnv
    from trainer.shield import ShieldedEnv



class WindLink:
    """Owns the zenoh session + WindClient, and the wind-server subprocess when it had to start one."""

    def __init__(self, model: str, endpoint: str = DEFAULT_ENDPOINT, start_server: bool = True,
                 log_path: str | None = None, start_timeout_s: float = 120.0, request_timeout_s: float = 30.0,
                 checkpoint: str | None = None, precision: str | None = None, outage_s: float = 0.0) -> None:
        """``precision``: the surrogate server's ``--precision`` when this link starts one (None: its default).
        ``outage_s``: how long a source waits for the wind service to come back (0: fail at once); a server this
        link started is restarted by its supervisor meanwhile, and a supervisor that gave up ends the wait."""
        self.model = model
        self.endpoint = endpoint
        self.start_server = start_server
        extra = ("--precision", precision) if precision and model == "surrogate" else ()
        self.spec = WindServerSpec(model=model, listen=endpoint, checkpoint=checkpoint, log_path=log_path,
                                   extra_args=extra)
        self.start_timeout_s = start_timeout_s
        self.outage_s = outage_s
        self.request_timeout_s = request_timeout_s
        self.session: Any = None
        self.client: Any = None
        self.supervisor: WindSupervisor | None = None
        self.sources: list[Any] = []
        self.started_server = False

    def open(self) -> "WindLink":
        from protocol.client import ClientConfig, WindClient

        # WINDSAR_ZENOH_* (mode, connect, credentials, TLS) apply on top, e.g. a client of a router in compose
        zcfg = ZenohSessionConfig(mode="peer", connect=(self.endpoint,), shared_memory=False).with_env()
        self.session = zcfg.open()
        try:
            self.client = WindClient(self.session, ClientConfig(timeout_s=self.request_timeout_s))
            healthy = probe_health(self.client, timeout_s=1.5)
            if any(h.model == self.model for h in healthy):
                return self
            if healthy:
                raise RuntimeError(
                    f"a wind server at {self.endpoint} serves {sorted({h.model for h in healthy})}, not "
                    f"{self.model!r}; stop it (make down) or pass another endpoint (--wind-endpoint)")
            if not self.start_server:
                raise RuntimeError(f"no wind server answers at {self.endpoint}; start one "
                                   f"(python -m wind_server serve --model {self.model}) or drop --no-start-server")
            from tqdm import tqdm

            self.supervisor = WindSupervisor(self.spec, self.client, SupervisorConfig(
                start_timeout_s=self.start_timeout_s), say=tqdm.write)
            self.started_server = True
            self.supervisor.start()       # raises ServerStartError (its log's last lines) when it never serves
            self.client.wait_for_replicas(1, timeout_s=10.0)
        except BaseException:
            self.close()
            raise
        return self

    def forecaster(self) -> Any:
        """The forecast observation's source: this link's wind server, the surrogate for the reported inlet
        (``sim_server.forecast.ServedForecaster``); the link must be open."""
        from sim_server.forecast import ServedForecaster

        if self.client is None:
            raise RuntimeError("WindLink.forecaster: open() the link first")
        return ServedForecaster(self.client, model=self.model)

    def source(self, prefetch: bool = True) -> Any:
        """A fresh ``sim_server.wind.ProtocolWind`` for one env (closed by ``close``)."""
        from protocol.transfer import TransferConfig
        from sim_server.wind import ProtocolWind

        src = ProtocolWind(self.client, TransferConfig(model=self.model, timeout_s=self.request_timeout_s,
                                                       outage_s=self.outage_s),
                           prefetch=prefetch, on_outage=self._on_outage)
        self.sources.append(src)
        return src

    @property
    def restarts(self) -> int:
        """Restarts of the server this link started (0 when it started none)."""
        return 0 if self.supervisor is None else self.supervisor.restarts

    def _on_outage(self, message: str) -> None:
        """A source waits for the wind service: say so; stop waiting when our server's supervisor gave up."""
        from tqdm import tqdm

        tqdm.write(message)
        if self.supervisor is not None and self.supervisor.failure:
            raise RuntimeError(self.supervisor.failure)

    def close(self) -> None:
        for s in self.sources:
            try:
                s.close()
            except Exception as e:  # keep closing the rest; report what failed
                print(f"warning: closing a wind source failed: {e}")
        self.sources.clear()
        if self.supervisor is not None:     # before the client: a restart in progress still probes health
            self.supervisor.stop()
            self.supervisor = None
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.session is not None:
            self.session.close()
            self.session = None

    def __enter__(self) -> "WindLink":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


def sim_task(task: TaskConfig, max_episode_s: float | None = None) -> TaskConfig:
    """``task`` with the time limit ``max_episode_s`` (None: its own)."""
    return task if max_episode_s is None else dataclasses.replace(task, max_episode_s=float(max_episode_s))


def make_sim_config(num_envs: int, seed: int, task: TaskConfig, wind_source: str = "none",
                    overrides: dict[str, Any] | None = None, **extra: Any) -> Any:
    """``SimConfig`` with ``overrides`` (JSON-able dict of SimConfig fields; ``task_max_episode_s`` sets the time
    limit) and ``extra`` keyword fields."""
    from sim_server.config import SimConfig

    ov = dict(overrides or {})
    max_ep = ov.pop("task_max_episode_s", None)
    base = SimConfig.from_dict({**ov, **extra, "num_envs": num_envs, "seed": seed, "wind_source": wind_source})
    return dataclasses.replace(base, task=sim_task(task, max_ep))


def make_env(sim_cfg: Any, wind: Any = None, shield: Any = None, forecaster: Any = None) -> DistrictVecEnv | ShieldedEnv:
    """The simulator's vectorised env; wrapped in ``trainer.shield.ShieldedEnv`` when ``shield`` (a
    ``ShieldConfig``) is enabled. ``forecaster``: the forecast observation's source (``sim_cfg.forecast``)."""
    from sim_server.vec_env import DistrictVecEnv

    env: DistrictVecEnv | ShieldedEnv = DistrictVecEnv(sim_cfg, wind=wind, forecaster=forecaster)
    if shield is not None and shield.enabled:
        from trainer.shield import ShieldedEnv

        env = ShieldedEnv(env, shield)
    return env


def repo_root() -> Path:
    return Path(__file__).resolve().parents[1]

"""Where the learner runs and how many simulator processes a run uses: ``protocol.device``,
``trainer.distributed`` (torchrun ranks) and ``trainer.placement`` (``--sim-workers``), hand-computed; the GPU
itself is faked by the GPU count the resolvers take, so these run on any machine."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from protocol.device import DeviceError, device_problem, resolve_device
from trainer.distributed import RankInfo, rank_device, rank_endpoint, rank_run_dir, rank_seed
from trainer.placement import auto_sim_workers, sim_workers_for, sim_workers_problem

REPO = Path(__file__).resolve().parents[2]


def test_device_text_is_checked_without_torch() -> None:
    for ok in ("auto", "cpu", "cuda", "cuda:0", "CUDA:3", " cpu "):
        assert device_problem(ok) is None, ok
    for bad in ("gpu", "cuda:", "cuda:-1", "cuda:x", "", "mps", 0):
        assert device_problem(bad) is not None, bad


@pytest.mark.parametrize(("spec", "gpus", "want"), [("cpu", 0, "cpu"), ("cpu", 2, "cpu"), ("auto", 0, "cpu"),
                                                    ("auto", 2, "cuda:0"), ("cuda", 1, "cuda:0"),
                                                    ("cuda:1", 2, "cuda:1")])
def test_resolve_device(spec: str, gpus: int, want: str) -> None:
    assert resolve_device(spec, gpus=gpus) == want


@pytest.mark.parametrize(("spec", "gpus", "words"), [("cuda", 0, "no GPU here"), ("cuda:2", 2, "cuda:0 to cuda:1"),
                                                     ("gpu", 1, "expected auto, cpu, cuda")])
def test_a_device_that_is_not_there_is_one_line_naming_the_flag(spec: str, gpus: int, words: str) -> None:
    with pytest.raises(DeviceError) as e:
        resolve_device(spec, "--device", gpus=gpus)
    assert str(e.value).startswith("--device ") and words in str(e.value) and "\n" not in str(e.value)


def test_ranks_from_torchrun_variables() -> None:
    assert RankInfo.from_env({}) == RankInfo(1, 0, 0)
    r = RankInfo.from_env({"WORLD_SIZE": "4", "RANK": "3", "LOCAL_RANK": "1"})
    assert (r.distributed, r.main, r.rank, r.local_rank) == (True, False, 3, 1)
    for bad in ({"WORLD_SIZE": "two"}, {"WORLD_SIZE": "2", "RANK": "2"}):
        with pytest.raises(ValueError, match="torchrun"):
            RankInfo.from_env(bad)


def test_each_rank_gets_its_gpu_seed_endpoint_and_log_dir() -> None:
    one, r1 = RankInfo(), RankInfo(2, 1, 1)
    assert rank_device("auto", one, gpus=0) == "cpu"             # one process: as resolve_device
    assert rank_device("auto", r1, gpus=2) == rank_device("cuda", r1, gpus=2) == "cuda:1"
    with pytest.raises(DeviceError, match="no CPU multi-process mode"):
        rank_device("cpu", r1, gpus=2)
    with pytest.raises(DeviceError, match="trains on cuda:1"):
        rank_device("cuda:0", r1, gpus=2)
    assert rank_seed(7, one) == 7 and rank_seed(7, r1) == 1_000_007
    assert rank_seed(2**32 - 1, r1) == (2**32 - 1 + 1_000_000) % 2**32
    assert rank_endpoint("tcp/127.0.0.1:7447", one) == "tcp/127.0.0.1:7447"
    assert rank_endpoint("tcp/127.0.0.1:7447", r1) == "tcp/127.0.0.1:7448"
    assert rank_endpoint("unixsock-stream//tmp/w.sock", r1) == "unixsock-stream//tmp/w.sock.rank1"
    assert rank_run_dir("runs/t", one) == Path("runs/t")
    assert rank_run_dir("runs/t", r1) == Path("runs/t/ranks/rank1")


def test_sim_workers_rule() -> None:
    # max(1, min(cores - learner_threads - 1, num_envs // 16))
    assert auto_sim_workers(cores=2, learner_threads=1, num_envs=64) == 1      # this machine: 0 spare -> 1
    assert auto_sim_workers(cores=16, learner_threads=1, num_envs=64) == 4     # 64 // 16
    assert auto_sim_workers(cores=16, learner_threads=1, num_envs=1024) == 14  # 16 - 1 - 1
    assert auto_sim_workers(cores=16, learner_threads=4, num_envs=8) == 1
    assert sim_workers_for("auto", num_envs=64, learner_threads=1, wind=False, cores=16) == 4
    assert sim_workers_for("auto", num_envs=64, learner_threads=1, wind=True, cores=16) == 1   # wind: one process
    assert sim_workers_for("3", num_envs=64, learner_threads=1, wind=False) == 3
    assert sim_workers_for(8, num_envs=4, learner_threads=1, wind=False) == 4                   # one env each at most
    assert sim_workers_problem("auto") is None and sim_workers_problem("0") and sim_workers_problem("two")


def test_training_refuses_a_gpu_that_is_not_there_in_one_line(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is here: --device cuda is valid")
    p = subprocess.run([sys.executable, "-m", "trainer.main", "--check-args", "--run-dir", str(tmp_path / "r"),
                        "--device", "cuda"], cwd=REPO, capture_output=True, text=True, timeout=60)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "--device cuda" in lines[0] and "no GPU" in lines[0], p.stderr

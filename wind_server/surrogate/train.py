"""Train the wind surrogate on the CPU, in resumable chunks.

    flock /tmp/windsar-heavy.lock .venv/bin/python -m wind_server.surrogate.train [--epochs 60] [--loss rel_l2]
    flock /tmp/windsar-heavy.lock .venv/bin/python -m wind_server.surrogate.train --resume      # next chunk

Each call trains for at most ``--chunk-minutes`` (saving the resumable state every ``--save-minutes`` to
``runs/wind_surrogate/state.pt``) and exports the best-validation model to ``checkpoints/wind_surrogate.pt``
with its config, normalisation, split and metrics in ``checkpoints/wind_surrogate.json``. A fresh run loads the
cases (store + case folders), splits them by layout (``data/wind_split.json``) and fixes the case list, so a
resumed run trains on exactly the same data. One epoch = every training case under all 8 symmetries.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from protocol.cli import OneLineParser
from protocol.dataclass_cli import add_dataclass_args, dataclass_from_args
from protocol.device import DeviceError, add_device_arg, resolve_device
from wind_server.data.cases import Case
from wind_server.data.dataset import build_tensors
from wind_server.data.splits import SplitConfig, make_split, save_split
from wind_server.data.store import case_id, load_all_cases, load_store
from wind_server.surrogate.losses import LOSSES, STRONG_WEIGHT, STRONG_ZONE_U, loss_fn, rel_l2_velocity
from wind_server.surrogate.model import ModelConfig, SurrogateNet, count_parameters
from wind_server.surrogate.recipe import RECIPES, recipe_for, scale_recipe
from wind_server.surrogate.start import TRAIN_ONLY, load_init, normalisation_heads, trainable_parameters

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CKPT = ROOT / "checkpoints" / "wind_surrogate.pt"
DEFAULT_STATE = ROOT / "runs" / "wind_surrogate" / "state.pt"


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 60
    batch_size: int = 8
    lr: float = 2e-3
    weight_decay: float = 1e-5
    loss: str = "rel_l2"
    p_weight: float = 0.25
    strong_weight: float = STRONG_WEIGHT  # rel_l2_strong: weight of the strong-zone term
    strong_zone_u: float = STRONG_ZONE_U  # rel_l2_strong: |u| / U_in from which a cell is strong wind
    div_weight: float = 0.0           # > 0: + this x the continuity residual (losses.rel_divergence), rel_l2 losses
    train_only: str = "all"           # "all" the parameters, or "refiner": the first stage frozen
    seed: int = 0
    threads: int = 1                  # measured: 2 threads 24 ms/sample on idle cores, but ~300 ms/sample beside the CFD generator (1: ~46)
    chunk_minutes: float = 12.0
    save_minutes: float = 3.0
    max_train_cases: int = 0          # 0 = all (small values for tests)
    pseudo: str = ""                  # store npz of extra districts: teacher-labelled (wind_server.surrogate.distill)
                                      # or low-fidelity OpenFOAM (data/wind_steady_f16.npz), "" = none
    pseudo_symmetries: int = 1        # samples per extra district: 1 (as stored) or 8 (all symmetries)
    pseudo_only: bool = False         # train on the extra districts alone (pre-training; validation stays URANS)
    init_from: str = ""               # checkpoint whose weights (and model config) start the run, "" = random
    train_layouts: int = 0            # > 0: only this many training layouts (a seeded random subset), validation
                                      # unchanged (benchmarks.wind_learning_curve)


def evaluate(net: SurrogateNet, x: torch.Tensor, y: torch.Tensor, air: torch.Tensor, bs: int = 16) -> np.ndarray:
    """(M,) per-sample velocity relative L2 over air cells."""
    net.eval()
    out = []
    dev = next(net.parameters()).device       # the data stay on the CPU; each batch crosses to the net's device
    with torch.inference_mode():
        for i in range(0, x.shape[0], bs):
            xb, ab = x[i:i + bs].to(dev), air[i:i + bs].to(dev)
            out.append(rel_l2_velocity(net(xb, ab), y[i:i + bs].to(dev), ab).cpu())
    return torch.cat(out).numpy()


def _select(cases: list[Case], names: list[list[Any]]) -> list[Case]:
    by = {(c.name, c.wind.speed_ms): c for c in cases}
    missing = [n for n in names if tuple(n) not in by]
    if missing:
        raise FileNotFoundError(f"resume: {len(missing)} training cases of the saved run are gone "
                                f"(e.g. {missing[0]}); start a fresh run without --resume")
    return [by[tuple(n)] for n in names]


def load_pseudo_stores(paths: str) -> list[Case]:
    """The cases of one store or of several, comma-separated (``a.npz,b.npz``); raises if a file is missing, if
    the stores mix fidelities (teacher labels and steady CFD train different heads) or if a district repeats."""
    cases: list[Case] = []
    for part in [q.strip() for q in paths.split(",") if q.strip()]:
        p = Path(part)
        if not p.is_file():
            raise FileNotFoundError(f"--pseudo {p}: no such file; make it with python -m wind_server.surrogate.distill "
                                    "or python -m wind_server.data.store build")
        cases += load_store(p)
    if not cases:
        raise ValueError(f"--pseudo {paths!r}: no cases in these stores")
    kinds = {c.fidelity for c in cases}
    if len(kinds) > 1:
        raise ValueError(f"--pseudo {paths}: the stores mix fidelities {sorted(kinds)}; train one kind at a time")
    seen: set[tuple] = set()
    for c in cases:
        key = case_id(c)
        if key in seen:
            raise ValueError(f"--pseudo {paths}: case {c.name} is held twice; build the stores with --exclude")
        seen.add(key)
    return cases


def _add_pseudo(path: str, mcfg: ModelConfig, x: torch.Tensor, y: torch.Tensor, air: torch.Tensor,
                real: list[Case], symmetries: int = 1, only: bool = False,
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """Append the extra districts of ``path`` (teacher-labelled or low-fidelity CFD; ``symmetries`` samples each,
    in the network's frame) to the training tensors, or use them alone (``only``); raises ValueError if an
    extra district equals a real layout (it could leak a test layout). Also returns the extra samples' output
    head (1 for low-fidelity labels of a model with ``fidelity_heads``, else 0)."""
    if symmetries not in (1, 8):
        raise ValueError(f"pseudo_symmetries must be 1 or 8, got {symmetries}")
    pseudo = load_pseudo_stores(path)
    clash = {c.layout_key for c in pseudo} & {c.layout_key for c in real}
    if clash:
        raise ValueError(f"--pseudo {path}: {len(clash)} districts equal CFD layouts (e.g. {sorted(clash)[0]})")
    xp, yp, ap = build_tensors(pseudo, symmetries=tuple(range(symmetries)), channels=mcfg.channels,
                               canonical=mcfg.canonical)
    head = 1 if mcfg.fidelity_heads and pseudo[0].fidelity != "urans" else 0
    hp = torch.full((xp.shape[0],), head, dtype=torch.int64)
    if only:
        return xp, yp, ap, hp, len(pseudo)
    h = torch.zeros(x.shape[0], dtype=torch.int64)
    return torch.cat([x, xp]), torch.cat([y, yp]), torch.cat([air, ap]), torch.cat([h, hp]), len(pseudo)


def export(net: SurrogateNet, mcfg: ModelConfig, tcfg: TrainConfig, meta: dict, path: Path) -> None:
    """Write the model-only checkpoint (loadable with weights_only=True) and its JSON beside it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"format": "windsar-surrogate-v1", "model_config": asdict(mcfg), "state_dict": net.state_dict(),
            "channels": list(mcfg.channels)}
    tmp = path.with_suffix(".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    info = {"model_config": asdict(mcfg), "train_config": asdict(tcfg), "channels": list(mcfg.channels),
            "normalisation": {"in_mean": net.in_mean.tolist(), "in_std": net.in_std.tolist(),
                              "out_std": net.out_std.tolist(),
                              "targets": "u_x/U_in, u_y/U_in, p/U_in^2 (Reynolds independence)"},
            "parameters": count_parameters(net), **meta}
    path.with_suffix(".json").write_text(json.dumps(info, indent=1))


def subset_layouts(cases: list[Case], n: int, seed: int) -> list[Case]:
    """The cases of ``n`` layouts drawn without replacement (``default_rng(seed)`` over the sorted layout keys);
    the draw for a smaller ``n`` is a prefix of the draw for a larger one, so learning-curve subsets are nested."""
    keys = sorted({c.layout_key for c in cases})
    if not 0 < n <= len(keys):
        raise ValueError(f"train_layouts={n}: must be in 1..{len(keys)} (the training layouts available)")
    keep = {keys[i] for i in np.random.default_rng(seed).permutation(len(keys))[:n]}
    return [c for c in cases if c.layout_key in keep]


def train(tcfg: TrainConfig, mcfg: ModelConfig, resume: bool, ckpt: Path, state_path: Path,
          dirs: list[Path] | None = None, more_epochs: int = 0, cases: list[Case] | None = None,
          device: str = "cpu") -> dict:
    """Train (or resume) in one chunk of at most ``tcfg.chunk_minutes``. ``more_epochs`` (with ``resume``)
    extends a run: a new one-cycle schedule at half the peak learning rate over that many further epochs.
    ``cases``: the data instead of ``load_all_cases(dirs)`` (a caller that runs several trainings on one
    fixed set). ``device``: ``cpu`` or ``cuda:N`` (resolved); the data stay on the CPU, each batch crosses."""
    torch.set_num_threads(tcfg.threads)
    t_start = time.time()
    state = torch.load(state_path, weights_only=True, map_location="cpu") if resume else None
    if resume and state is None:
        raise FileNotFoundError(f"--resume: no state at {state_path}; start without --resume")
    if state is not None:
        tcfg = replace(TrainConfig(**json.loads(state["train_config"])), chunk_minutes=tcfg.chunk_minutes)
        sched_start, sched_lr = int(state.get("sched_start", 0)), float(state.get("sched_lr", tcfg.lr))
        if more_epochs > 0:
            sched_start, sched_lr = int(state["epoch"]), 0.5 * tcfg.lr
            tcfg = replace(tcfg, epochs=int(state["epoch"]) + more_epochs)
        mcfg = ModelConfig.from_json_dict(json.loads(state["model_config"]))
    else:
        sched_start, sched_lr = 0, tcfg.lr
    torch.manual_seed(tcfg.seed)
    cases = load_all_cases(dirs) if cases is None else cases
    if state is None:
        split = make_split([c.layout_key for c in cases], [c.name for c in cases], SplitConfig())
        if ckpt.resolve() == DEFAULT_CKPT.resolve():  # the official split goes with the shipped model only
            save_split(split)
        parts = {p: [c for c in cases if c.name in set(split[p]["cases"])] for p in ("train", "val", "test")}
        if tcfg.max_train_cases:
            parts["train"], parts["val"] = parts["train"][:tcfg.max_train_cases], parts["val"][:2]
        if tcfg.train_layouts:
            parts["train"] = subset_layouts(parts["train"], tcfg.train_layouts, tcfg.seed)
        names = {p: [[c.name, c.wind.speed_ms] for c in v] for p, v in parts.items()}
    else:
        names = json.loads(state["names"])
        parts = {p: _select(cases, names[p]) for p in ("train", "val")}
    if not parts["train"] or not parts["val"]:
        raise ValueError(f"need training and validation layouts, got {len(parts['train'])} / {len(parts['val'])}")
    xtr, ytr, atr = build_tensors(parts["train"], channels=mcfg.channels, canonical=mcfg.canonical)
    n_pseudo = 0
    htr = torch.zeros(xtr.shape[0], dtype=torch.int64)
    if tcfg.pseudo:
        xtr, ytr, atr, htr, n_pseudo = _add_pseudo(tcfg.pseudo, mcfg, xtr, ytr, atr, cases, tcfg.pseudo_symmetries,
                                              tcfg.pseudo_only)
    elif tcfg.pseudo_only:
        raise ValueError("pseudo_only needs --pseudo (the districts to train on)")
    xva, yva, ava = build_tensors(parts["val"], channels=mcfg.channels, canonical=mcfg.canonical)
    net = SurrogateNet(mcfg)
    if state is None and tcfg.init_from:
        load_init(net, tcfg.init_from)   # its normalisation too
    elif state is None:
        net.set_normalisation(*normalisation_heads(xtr, ytr, atr, htr, mcfg))
    net = net.to(device, memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch stubs omit memory_format
    opt = torch.optim.AdamW(trainable_parameters(net, tcfg.train_only), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    steps_per_epoch = math.ceil(xtr.shape[0] / tcfg.batch_size)
    total = (tcfg.epochs - sched_start) * steps_per_epoch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=sched_lr, total_steps=total,
                                                pct_start=0.1 if sched_start == 0 else 0.05)
    hist: list = []
    epoch, best, train_s = 0, float("inf"), 0.0
    if state is not None:
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        if more_epochs <= 0:
            sched.load_state_dict(state["scheduler"])
        epoch, best, train_s = int(state["epoch"]), float(state["best_val"]), float(state["train_s"])
        hist = json.loads(state["history"])
    best_sd = state["best_model"] if state is not None else None

    def save_state() -> None:
        state_path.parent.mkdir(parents=True, exist_ok=True)
        blob = {"model": net.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "epoch": epoch, "best_val": best, "train_s": train_s, "best_model": best_sd,
                "sched_start": sched_start, "sched_lr": sched_lr,
                "train_config": json.dumps(asdict(tcfg)), "model_config": json.dumps(asdict(mcfg)),
                "names": json.dumps(names), "history": json.dumps(hist)}
        tmp = state_path.with_suffix(".tmp")
        torch.save(blob, tmp)
        tmp.replace(state_path)

    from tqdm import tqdm
    rng = np.random.default_rng(tcfg.seed + epoch)
    last_save = time.time()
    bar = tqdm(total=tcfg.epochs, initial=epoch, desc=f"train ({tcfg.loss})", unit="epoch")
    while epoch < tcfg.epochs and time.time() - t_start < 60 * tcfg.chunk_minutes:
        t0 = time.time()
        net.train()
        perm = rng.permutation(xtr.shape[0])
        losses = []
        for i in range(0, len(perm), tcfg.batch_size):
            j = torch.from_numpy(perm[i:i + tcfg.batch_size])
            xb = xtr[j].to(device).contiguous(memory_format=torch.channels_last)
            ab, yb = atr[j].to(device), ytr[j].to(device)
            pred = net.forward_heads(xb, ab)
            if mcfg.fidelity_heads:   # each sample's own head: URANS (0) or low fidelity (1)
                pred = torch.where(htr[j].to(device).view(-1, 1, 1, 1) == 1, pred[:, 3:], pred[:, :3])
            loss = loss_fn(tcfg.loss, pred, yb, ab, net.out_std[:3], tcfg.p_weight, tcfg.strong_weight,
                           tcfg.strong_zone_u, tcfg.div_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
        val = evaluate(net, xva, yva, ava)
        epoch += 1
        train_s += time.time() - t0
        hist.append({"epoch": epoch, "loss": float(np.mean(losses)), "val_rel_l2": float(val.mean()),
                     "train_s": round(train_s, 1)})
        if val.mean() < best:
            best = float(val.mean())
            best_sd = {k: v.clone() for k, v in net.state_dict().items()}
        bar.update(1)
        bar.set_postfix(loss=f"{np.mean(losses):.4f}", val=f"{val.mean():.4f}", best=f"{best:.4f}")
        if time.time() - last_save > 60 * tcfg.save_minutes:
            save_state()
            last_save = time.time()
    bar.close()
    save_state()
    export_net = SurrogateNet(mcfg)
    export_net.load_state_dict(best_sd if best_sd is not None else net.state_dict())   # copied to the CPU
    meta = {"epochs_done": epoch, "train_seconds": round(train_s, 1), "best_val_rel_l2": best,
            "finished": epoch >= tcfg.epochs, "history": hist,
            "data": {p: len(v) for p, v in names.items()},
            "layouts": {p: len({c.layout_key for c in parts[p]}) for p in parts},
            "split_file": "data/wind_split.json", "samples_per_epoch": int(xtr.shape[0]),
            "pseudo_cases": n_pseudo, "pseudo_file": tcfg.pseudo or None, "init_from": tcfg.init_from or None,
            "augmentation": ("none: each case in its canonical frame (wind in [0, 45] deg), the model is "
                             "equivariant by construction" if mcfg.canonical else
                             "8 dihedral symmetries of the square per case"), "cases": names}
    export(export_net, mcfg, tcfg, meta, ckpt)
    return {"epochs_done": epoch, "best_val_rel_l2": best, "train_seconds": round(train_s, 1),
            "finished": epoch >= tcfg.epochs, "checkpoint": str(ckpt)}


def _levels(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated level numbers like 1,2; got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m wind_server.surrogate.train", description=__doc__.split("\n")[0],
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    m = ModelConfig()
    ap.add_argument("--resume", action="store_true", help="continue the run saved in --state")
    ap.add_argument("--more-epochs", type=int, default=0,
                    help="with --resume: extend a run by this many epochs (new one-cycle schedule, half peak lr)")
    train_flags = add_dataclass_args(ap, TrainConfig, choices={"loss": LOSSES, "train_only": TRAIN_ONLY}, helps={
        "weight_decay": "AdamW decoupled weight decay",
        "max_train_cases": "use at most this many training cases (0 = all; small values for tests)",
        "train_layouts": "train on a seeded random subset of this many training layouts (validation unchanged)",
        "pseudo": "store npz of extra districts, or several comma-separated: teacher-labelled (python -m "
                  "wind_server.surrogate.distill) or low-fidelity OpenFOAM (data/wind_steady_f16.npz)",
        "pseudo_symmetries": "samples per extra district: 1 (as stored) or 8 (all symmetries)",
        "pseudo_only": "train on the extra districts alone (pre-training); validation stays on the URANS cases",
        "init_from": "start from this checkpoint's weights and model config",
        "div_weight": "weight of the continuity residual ||div u|| (losses.rel_divergence); 0 = none",
        "train_only": "refiner: train the second stage alone, the first stage frozen (needs --refiner-channels)"})
    ap.add_argument("--base-channels", type=int, default=m.base_channels)
    ap.add_argument("--depth", type=int, default=m.depth)
    ap.add_argument("--convs-per-level", type=int, default=m.convs_per_level, help="3x3 convs per U-Net level")
    ap.add_argument("--norm", choices=["group", "none"], default=m.norm)
    ap.add_argument("--label-encoding", choices=["onehot", "scaled"], default=m.label_encoding)
    ap.add_argument("--rays", action="store_true", help="add the ray-distance input channels (geometry.RAY_CHANNELS)")
    ap.add_argument("--canonical", action="store_true",
                    help="train in the canonical frame (wind turned into [0, 45] deg; one sample per case)")
    ap.add_argument("--fidelity-heads", action="store_true",
                    help="a second output head trained on low-fidelity (steady) --pseudo labels; inference uses the "
                         "URANS head")
    ap.add_argument("--spectral-levels", type=_levels, default=(), metavar="L,L",
                    help="decoder levels (0 = full grid, 1 = half, ...) followed by a global Fourier filter block "
                         "(model.SpectralMix); with --init-from the blocks start as the identity")
    ap.add_argument("--spectral-modes", type=int, default=m.spectral_modes, help="Fourier modes per axis kept")
    ap.add_argument("--refiner-channels", type=int, default=0,
                    help="add a second-stage U-Net (model.Refiner) with this many channels; with --init-from it "
                         "starts as the identity")
    ap.add_argument("--refiner-depth", type=int, default=m.refiner_depth, help="down-samplings of the refiner")
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CKPT)
    ap.add_argument("--state", type=Path, default=DEFAULT_STATE)
    ap.add_argument("--dirs", nargs="*", type=Path, default=None, help="case folders (default: shared + generated)")
    add_device_arg(ap, default="auto", what="the training")
    ap.add_argument("--recipe", choices=RECIPES, default="auto",
                    help="base: v0.6's width and epochs; large: 3x the width (~9x the parameters), 2x the epochs, "
                         "4x the batch; auto: large on a GPU, base on the CPU (wind_server/surrogate/recipe.py)")
    a = ap.parse_args(argv)
    try:
        device = resolve_device(a.device)
    except DeviceError as e:
        ap.error(str(e))
    tcfg = dataclass_from_args(TrainConfig, a, train_flags)
    if a.init_from:
        if not Path(a.init_from).is_file():
            ap.error(f"--init-from {a.init_from}: no such checkpoint")
        mcfg = ModelConfig.from_json_dict(torch.load(a.init_from, weights_only=True)["model_config"])
        mcfg = replace(mcfg, fidelity_heads=mcfg.fidelity_heads or a.fidelity_heads)
        if a.spectral_levels and mcfg.spectral_levels and (tuple(a.spectral_levels), a.spectral_modes) != \
                (mcfg.spectral_levels, mcfg.spectral_modes):
            ap.error(f"--spectral-levels {list(a.spectral_levels)} / --spectral-modes {a.spectral_modes}: "
                     f"{a.init_from} already has blocks at {list(mcfg.spectral_levels)} with "
                     f"{mcfg.spectral_modes} modes; drop the flags or start from a plain checkpoint")
        if a.spectral_levels and not mcfg.spectral_levels:
            mcfg = replace(mcfg, spectral_levels=a.spectral_levels, spectral_modes=a.spectral_modes)
        if a.refiner_channels and mcfg.refiner_channels:
            ap.error(f"--refiner-channels: {a.init_from} already has a refiner ({mcfg.refiner_channels} channels); "
                     "drop the flag")
        if a.refiner_channels:
            mcfg = replace(mcfg, refiner_channels=a.refiner_channels, refiner_depth=a.refiner_depth)
    else:
        mcfg = ModelConfig.for_channels(a.rays, base_channels=a.base_channels, depth=a.depth,
                                        convs_per_level=a.convs_per_level,
                                        label_encoding=a.label_encoding, norm=a.norm, canonical=a.canonical,
                                        fidelity_heads=a.fidelity_heads, spectral_levels=a.spectral_levels,
                                        spectral_modes=a.spectral_modes, refiner_channels=a.refiner_channels,
                                        refiner_depth=a.refiner_depth)
        mcfg, tcfg = scale_recipe(mcfg, tcfg, recipe_for(a.recipe, device))
    if tcfg.train_only == "refiner" and not mcfg.refiner_channels:
        ap.error("--train-only refiner: the model has no refiner; add --refiner-channels N")
    if a.more_epochs and not a.resume:
        ap.error("--more-epochs extends a saved run: use it with --resume")
    print(json.dumps(train(tcfg, mcfg, a.resume, a.checkpoint, a.state, a.dirs, a.more_epochs, device=device)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

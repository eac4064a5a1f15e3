"""Training: ``train(data_dir, out_dir, epochs, ...) -> TrainResult``.

* Optimiser: AdamW (default; no weight decay on BatchNorm and biases) or SGD with Nesterov
  momentum; the learning rate warms up linearly over ``warmup_epochs`` and then follows a cosine
  to ``final_lr`` x ``lr``, per step.
* EMA of the weights (decay ramps up as ``ema_decay * (1 - exp(-updates / 2000))``); the EMA
  model is the one evaluated and written as the deployable weights.
* Every epoch writes ``out_dir/last.pt``: a weights file (:mod:`perception.weights`, loadable by
  :class:`perception.detector.Detector`) that also carries the training state: raw model,
  optimiser, step (the schedule's position), epoch, EMA updates, RNG states, history, best score.
  With a ``val`` split each epoch is evaluated (mAP@0.5 on the EMA model) and the best epoch is
  written to ``out_dir/best.pt`` (weights only). ``out_dir/results.csv`` has one row per epoch:
  learning rate, mean box / obj / cls / total loss, throughput, and the validation numbers.
* ``resume=True`` continues from ``out_dir/last.pt`` (same data order and augmentations as an
  uninterrupted run, given the same seed, batch and epochs). Without it an ``out_dir`` that already
  holds a run is refused rather than overwritten.
* The data order of epoch ``e`` is a permutation seeded by ``(seed, e)``; augmentation draws are
  seeded per item (see :mod:`perception.data`). torch's intra-op threads default to the cores
  available minus the data-loader workers, and are restored when training ends.
"""

from __future__ import annotations

import copy
import csv
import datetime as _dt
import math
import os
import random
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from perception.data import Augment, YoloDataset, collate_fn, label_box_sizes, resolve_dataset, worker_init
from perception.evaluate import EvalResult, evaluate_model
from perception.loss import LossWeights, YoloLoss
from perception.model import DetectorConfig, YoloDetector, anchor_fit, build_model, kmeans_anchors
from perception.types import CLASS_NAMES
from perception.weights import WeightsError, config_differences, load_weights, save_weights
from .errors import PerceptionError

CSV_FIELDS = ("epoch", "lr", "loss", "box", "obj", "cls", "images_per_s", "seconds",
              "val_map50", "val_map", "val_precision", "val_recall", "val_private_recall")


class TrainError(PerceptionError, RuntimeError):
    """Training cannot start or continue (one line)."""


@dataclass
class TrainResult:
    out_dir: Path
    last: Path                   # weights + training state of the last epoch
    best: Path | None            # weights of the best validation epoch (None without a val split)
    config: DetectorConfig
    start_epoch: int             # the first epoch (0-based) this call ran
    epochs: int                  # epochs completed, in total
    history: list = field(default_factory=list)     # one dict per epoch (CSV_FIELDS)
    best_map50: float | None = None
    images_per_s: float = 0.0    # training throughput of this call
    seconds: float = 0.0

    @property
    def final_loss(self) -> float | None:
        return self.history[-1]["loss"] if self.history else None


class ModelEMA:
    """Exponential moving average of a model's parameters and buffers."""

    def __init__(self, model: torch.nn.Module, decay: float = 0.9995, tau: float = 2000.0, updates: int = 0):
        self.ema = copy.deepcopy(model).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, updates

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        msd = model.state_dict()
        for k, v in self.ema.state_dict().items():
            if v.dtype.is_floating_point:
                v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
            else:
                v.copy_(msd[k])


def _param_groups(model: torch.nn.Module, weight_decay: float):
    decay, no_decay = [], []
    for m in model.modules():
        for name, p in m.named_parameters(recurse=False):
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm) or name == "bias":
                no_decay.append(p)
            else:
                decay.append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def lr_at(step: int, total: int, warmup: int, lr: float, final_lr: float) -> float:
    """Linear warm-up over ``warmup`` steps, then a cosine from ``lr`` to ``lr * final_lr``."""
    if step < warmup:
        return lr * (step + 1) / warmup
    t = (step - warmup) / max(1, total - warmup)
    return lr * (final_lr + (1 - final_lr) * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))


def _rng_state() -> dict:
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"torch": torch.get_rng_state(), "python": list(random.getstate()[1]),
            "numpy": [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)]}


def _set_rng_state(s: dict) -> None:
    torch.set_rng_state(s["torch"])
    random.setstate((3, tuple(s["python"]), None))
    name, keys, pos, has_gauss, cached = s["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))


def _write_csv(path: Path, rows: list) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]))
                        for k in CSV_FIELDS})
    os.replace(tmp, path)


def _available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _check_anchors(config: DetectorConfig, data_dir, given: bool, progress: bool) -> DetectorConfig:
    wh = label_box_sizes(data_dir, "train", config.img_size)
    if len(wh) < 2 * len(config.strides) * config.num_anchors:
        return config
    fit = anchor_fit(config, wh)
    if fit >= 0.98:
        return config
    if given:
        tqdm.write(f"warning: the config's anchors explain {fit:.1%} of the training boxes (kmeans_anchors refits them)")
        return config
    new = config.with_anchors(kmeans_anchors(wh, k=len(config.strides) * config.num_anchors))
    if progress:
        tqdm.write(f"anchors: the defaults explain {fit:.1%} of the training boxes; k-means anchors "
                   f"explain {anchor_fit(new, wh):.1%}: {[list(a) for a in new.anchors]}")
    return new


def train(data_dir: str | Path, out_dir: str | Path, epochs: int = 100, batch: int = 16,
          img_size: int | None = None, config: DetectorConfig | None = None, lr: float = 2e-3,
          seed: int = 0, resume: bool = False, progress: bool = True, device: str = "cpu",
          workers: int = 0, *, optimizer: str = "adamw", weight_decay: float | None = None,
          momentum: float = 0.937, warmup_epochs: float = 1.0, final_lr: float = 0.05,
          ema: bool = True, ema_decay: float = 0.9995, threads: int | None = None,
          augment: bool | Augment = True, loss_weights: LossWeights | None = None,
          val_every: int = 1, max_batches: int | None = None, grad_clip: float = 10.0, auto_anchors: bool = True,
          callback: Callable[[dict], None] | None = None, init: str | Path | None = None) -> TrainResult:
    """Train a detector on a YOLO-layout data set (see the module docstring).

    ``img_size`` overrides ``config.img_size`` (default 416); ``config`` defaults to
    ``DetectorConfig`` with the data set's class names (anchors scaled to ``img_size``).
    ``auto_anchors``: on a fresh run, measure how many training boxes the anchors can explain
    (shape ratio < 4); below 98 % the anchors of a default config are replaced by k-means
    anchors of the training boxes, a given config's only draw a warning. ``max_batches`` caps
    the batches per epoch (smoke runs). ``callback(row)`` is called after each epoch's
    checkpoint is written. ``init``: a weights file to start a fresh run from (fine-tuning: its
    config, anchors included, and weights; a fresh optimiser and schedule); ignored on resume."""
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    last_path, best_path, csv_path = out_dir / "last.pt", out_dir / "best.pt", out_dir / "results.csv"
    if optimizer not in ("adamw", "sgd"):
        raise TrainError(f"optimizer must be 'adamw' or 'sgd', got {optimizer!r}")
    if epochs < 1 or batch < 1:
        raise TrainError(f"epochs and batch must be positive, got {epochs}, {batch}")
    spec = resolve_dataset(data_dir)
    if "train" not in spec.splits:
        raise TrainError(f"{data_dir}: no train split (have {sorted(spec.splits)})")

    ckpt = None
    init_state = None
    if resume:
        if not last_path.exists():
            raise TrainError(f"{out_dir}: nothing to resume (no last.pt)")
        try:
            ckpt = load_weights(last_path, train_state=True)
        except WeightsError as e:
            raise TrainError(f"cannot resume: {e}") from None
        if not ckpt.train_state:
            raise TrainError(f"{last_path}: holds no training state (a weights-only file)")
        if config is not None and config_differences(config, ckpt.config):
            raise TrainError(f"{last_path}: the run's config differs from the one given "
                             f"({', '.join(config_differences(config, ckpt.config))})")
        config = ckpt.config if img_size is None else replace(ckpt.config, img_size=img_size)
    elif last_path.exists():
        raise TrainError(f"{out_dir}: holds a run (last.pt); resume=True continues it, or choose another out_dir")
    elif init is not None:
        try:
            ckpt_init = load_weights(init)
        except WeightsError as e:
            raise TrainError(f"cannot initialise: {e}") from None
        if config is not None and config_differences(config, ckpt_init.config):
            raise TrainError(f"{init}: its config differs from the one given "
                             f"({', '.join(config_differences(config, ckpt_init.config))})")
        config = ckpt_init.config if img_size is None else replace(ckpt_init.config, img_size=img_size)
        init_state = ckpt_init.state_dict
    else:
        given = config is not None
        if config is None:
            config = DetectorConfig(names=spec.names or CLASS_NAMES)
        if img_size is not None and img_size != config.img_size:
            if not given:   # the default anchors are for 416 px inputs: scale them with the input
                k = img_size / config.img_size
                config = replace(config, anchors=tuple(tuple((w * k, h * k) for w, h in a) for a in config.anchors))
            config = replace(config, img_size=img_size)
        if auto_anchors:
            config = _check_anchors(config, data_dir, given, progress)
    if spec.names is not None and tuple(spec.names) != tuple(config.names):
        raise TrainError(f"{data_dir}: data set classes {list(spec.names)} differ from the config's {list(config.names)}")

    prev_threads = torch.get_num_threads()
    torch.set_num_threads(threads or max(1, _available_cores() - workers))
    try:
        return _train(spec, data_dir, out_dir, config, ckpt, epochs, batch, lr, seed, progress, device, workers,
                      optimizer, weight_decay, momentum, warmup_epochs, final_lr, ema, ema_decay, augment,
                      loss_weights, val_every, max_batches, grad_clip, callback, last_path, best_path, csv_path,
                      t_start, init_state, None if init is None else str(init))
    finally:
        torch.set_num_threads(prev_threads)


def _train(spec, data_dir, out_dir, config, ckpt, epochs, batch, lr, seed, progress, device, workers,
           optimizer, weight_decay, momentum, warmup_epochs, final_lr, use_ema, ema_decay, augment,
           loss_weights, val_every, max_batches, grad_clip, callback, last_path, best_path, csv_path,
           t_start, init_state=None, init_name=None) -> TrainResult:
    device = torch.device(device)
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    aug = augment if isinstance(augment, Augment) else None
    train_ds = YoloDataset(data_dir, "train", config.img_size, augment=bool(augment), aug=aug, seed=seed,
                           num_classes=config.num_classes)
    val_ds = (YoloDataset(data_dir, "val", config.img_size, augment=False, num_classes=config.num_classes)
              if "val" in spec.splits else None)

    model: YoloDetector = build_model(config).to(device)
    if init_state is not None:
        try:
            model.load_state_dict(init_state)
        except RuntimeError as e:
            raise TrainError(f"{init_name}: weights do not fit the model ({str(e).splitlines()[0][:120]})") from None
    if weight_decay is None:
        weight_decay = 0.05 if optimizer == "adamw" else 5e-4
    groups = _param_groups(model, weight_decay)
    opt = (torch.optim.AdamW(groups, lr=lr, betas=(0.9, 0.999)) if optimizer == "adamw"
           else torch.optim.SGD(groups, lr=lr, momentum=momentum, nesterov=True))
    criterion = YoloLoss(config, loss_weights).to(device)
    ema = ModelEMA(model, ema_decay) if use_ema else None

    n = len(train_ds)
    nb = math.ceil(n / batch)
    if max_batches is not None:
        nb = min(nb, max(1, int(max_batches)))
    total_steps = epochs * nb
    warmup = min(max(1, round(warmup_epochs * nb)), max(1, total_steps // 2))

    start_epoch, step, history, best_fitness = 0, 0, [], -1.0
    if ckpt is not None:
        ts = ckpt.train_state
        try:
            model.load_state_dict(ts["model"])
            opt.load_state_dict(ts["optimizer"])
            if ema is not None:
                ema.ema.load_state_dict(ckpt.state_dict)
                ema.updates = int(ts.get("ema_updates", 0))
            start_epoch, step = int(ts["epoch"]), int(ts["step"])
            history = list(ts.get("history", []))
            best_fitness = float(ts.get("best_fitness", -1.0))
            _set_rng_state(ts["rng"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise TrainError(f"{last_path}: training state does not fit ({type(e).__name__}: "
                             f"{str(e).splitlines()[0][:120] if str(e) else ''})") from None
    if start_epoch >= epochs and progress:
        tqdm.write(f"{last_path}: already trained {start_epoch} of {epochs} epochs; nothing to do")

    def state_for_deploy():
        return (ema.ema if ema is not None else model).state_dict()

    def metadata(epoch, row, kind):
        return {"kind": kind, "epoch": epoch, "epochs": epochs, "data": str(data_dir), "train_images": n,
                "img_size": config.img_size, "batch": batch, "lr": lr, "optimizer": optimizer, "seed": seed,
                "ema": ema is not None, "init": init_name, "loss": row.get("loss"), "val_map50": row.get("val_map50"),
                "val_map": row.get("val_map"), "torch": torch.__version__,
                "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}

    run_images, run_time = 0, 0.0
    for epoch in range(start_epoch, epochs):
        model.train()
        train_ds.set_epoch(epoch)
        order = torch.randperm(n, generator=torch.Generator().manual_seed(seed * 1_000_003 + epoch)).tolist()
        order = order[:nb * batch]
        loader = DataLoader(train_ds, batch_size=batch, sampler=order, num_workers=workers,
                            collate_fn=collate_fn, worker_init_fn=worker_init if workers else None)
        sums = {"loss": 0.0, "box": 0.0, "obj": 0.0, "cls": 0.0}
        seen, t0 = 0, time.perf_counter()
        bar = tqdm(loader, total=nb, desc=f"epoch {epoch + 1}/{epochs}", leave=False, disable=not progress,
                   dynamic_ncols=True)
        cur_lr = lr
        for bi, (imgs, targets, _) in enumerate(bar):
            cur_lr = lr_at(step, total_steps, warmup, lr, final_lr)
            for g in opt.param_groups:
                g["lr"] = cur_lr
            x = imgs.to(device, non_blocking=True).float().div_(255)
            out = model(x)
            loss, parts = criterion(out, targets.to(device))
            if not torch.isfinite(loss):
                raise TrainError(f"epoch {epoch + 1} batch {bi + 1}: loss is {loss.item()} (lower lr?)")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
            opt.step()
            if ema is not None:
                ema.update(model)
            step += 1
            seen += len(imgs)
            sums["loss"] += loss.item()
            for k in ("box", "obj", "cls"):
                sums[k] += parts[k].item()
            bar.set_postfix(loss=f"{sums['loss'] / (bi + 1):.4f}", lr=f"{cur_lr:.2e}")
        bar.close()
        dt = time.perf_counter() - t0
        run_images += seen
        run_time += dt
        nbatches = max(1, bi + 1)
        row = {"epoch": epoch + 1, "lr": cur_lr, **{k: v / nbatches for k, v in sums.items()},
               "images_per_s": seen / dt if dt > 0 else 0.0, "seconds": dt}
        improved = False
        if val_ds is not None and ((epoch + 1) % val_every == 0 or epoch + 1 == epochs):
            res: EvalResult = evaluate_model(ema.ema if ema is not None else model, config, val_ds, batch=batch,
                                             progress=progress, device=device)
            row.update(val_map50=res.map50, val_map=res.map, val_precision=res.precision, val_recall=res.recall,
                       val_private_recall=res.private_recall)
            fitness = res.map50 if math.isfinite(res.map50) else -1.0
            if fitness > best_fitness or not best_path.exists():
                best_fitness, improved = max(fitness, best_fitness), True
        history.append(row)
        out_dir.mkdir(parents=True, exist_ok=True)
        if improved:
            save_weights(best_path, state_for_deploy(), config, metadata(epoch + 1, row, "best"))
        train_state = {"epoch": epoch + 1, "step": step, "model": model.state_dict(), "optimizer": opt.state_dict(),
                       "ema_updates": ema.updates if ema is not None else 0, "rng": _rng_state(),
                       "history": history, "best_fitness": best_fitness}
        save_weights(last_path, state_for_deploy(), config, metadata(epoch + 1, row, "last"), train_state)
        _write_csv(csv_path, history)
        if progress:
            msg = f"epoch {epoch + 1}/{epochs}  loss {row['loss']:.4f} (box {row['box']:.4f} obj {row['obj']:.4f} " \
                  f"cls {row['cls']:.4f})  lr {cur_lr:.2e}  {row['images_per_s']:.1f} img/s"
            if "val_map50" in row:
                msg += f"  val mAP@0.5 {row['val_map50']:.4f} mAP {row['val_map']:.4f}"
            tqdm.write(msg)
        if callback is not None:
            callback(dict(row))

    best_map50 = None
    vals = [r["val_map50"] for r in history if r.get("val_map50") is not None and math.isfinite(r["val_map50"])]
    if vals:
        best_map50 = max(vals)
    return TrainResult(out_dir=out_dir, last=last_path, best=best_path if best_path.exists() else None, config=config,
                       start_epoch=start_epoch, epochs=max(start_epoch, len(history)), history=history,
                       best_map50=best_map50, images_per_s=run_images / run_time if run_time > 0 else 0.0,
                       seconds=time.perf_counter() - t_start)

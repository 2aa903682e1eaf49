"""The one trainer: every objective (DynaMo and the baselines) is trained by this loop.

    for step in range(start, total):
        batch = windows.load(windows.batch(step))         # deterministic in (seed, step)
        lr = schedule(step)                                # warmup + cosine, or constant
        with autocast(bf16): out = objective(batch)        # dict of scalar losses, out["loss"] minimised
        out["loss"].backward(); clip_grad_norm_(grad_clip); optimizer.step()
        objective.on_step(step + 1, total)                 # EMA targets
        log / collapse guard / checkpoint every N steps

Run folder layout::

    RUN/config.json              PretrainConfig + data path + image size
    RUN/ckpt/step-000500/        model.safetensors, optim.safetensors, state.json  (written to a .tmp folder,
    RUN/ckpt/LATEST              then renamed; LATEST names the newest whole checkpoint)
    RUN/encoder.safetensors      the representation (frozen encoder for policies), + encoder.json
    RUN/tb/                      TensorBoard scalars: each loss term, lr, embed_std, frames/s
    RUN/log.jsonl                the same scalars as JSON lines

``max_seconds`` (``--time-limit``) stops after the step during which that much time has passed since the trainer
was built: a whole checkpoint is written, no encoder (the run is unfinished), and a resume finishes it with the
result an uninterrupted run would have had.

On CUDA: bf16 autocast, channels_last encoder and inputs (``channels_last``), ``torch.compile`` of the encoder
(``compile``), frames held on the GPU when they fit (:class:`WindowBatches`), and no per-step host sync from the
trainer (the non-finite-loss check reads a flag copied to pinned memory one step late, and always before a
checkpoint is written).

``resume=True`` continues from ``ckpt/LATEST`` exactly: model, optimiser and RNG states are restored and the
batches are a function of the step, so on CPU a resumed run's final weights equal an uninterrupted run's.
Under ``torchrun`` (WORLD_SIZE > 1) the objective is wrapped in DistributedDataParallel (gloo on CPU, nccl on
GPU, SyncBatchNorm for the ResNet on GPU); each rank takes its slice of the same global batch.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import torch
import torch.distributed as dist

from dynamo.errors import DynamoError
from dynamo.config import PretrainConfig
from dynamo.data.store import EpisodeStore
from dynamo.data.windows import WindowBatches, split_episodes
from dynamo.checkpoint import load_checkpoint, read_latest, save_checkpoint
from dynamo.settings import one_line
from dynamo.utils import bf16_supported, lr_factor, progress_bar, tensorboard_writer, write_json


# ---- the trainer ------------------------------------------------------------------------------------------
def channels_last_frames(frames: torch.Tensor) -> torch.Tensor:
    """(B, T, V, 3, H, W) -> the same values with NHWC strides, so that each (3, H, W) image (what the encoder sees
    after flattening B, T, V) is channels_last; no copy when they already are (WindowBatches' batches)."""
    nhwc = frames.permute(0, 1, 2, 4, 5, 3)
    return frames if nhwc.is_contiguous() else nhwc.contiguous().permute(0, 1, 2, 5, 3, 4)


class FiniteGuard:
    """Stops training on a non-finite loss or gradient norm (``on_bad(what, value, step)`` raises). On the CPU at
    once: a bad loss before the step's backward, a bad gradient (a finite loss can still give one) before the
    optimiser's update, so the weights stay finite. On CUDA without a host sync: the value is copied to pinned
    memory and read at the next check or at ``flush()``, which the trainer calls before every checkpoint, so no
    checkpoint holds such an update."""

    def __init__(self, device: torch.device, on_bad):
        self.lazy, self.on_bad, self.pending = device.type == "cuda", on_bad, []

    def check(self, value: torch.Tensor, step: int, what: str = "loss"):
        if not self.lazy:
            if not torch.isfinite(value):
                self.on_bad(what, value.item(), step)
            return
        if self.pending and self.pending[0][2] < step:
            self.flush()                                           # the earlier step's values, queued long ago
        host = value.detach().float().to("cpu", non_blocking=True)   # pinned: the copy is queued, not waited for
        done = torch.cuda.Event()
        done.record()
        self.pending.append((host, done, step, what))

    def flush(self):
        pending, self.pending = self.pending, []
        for host, done, step, what in pending:
            done.synchronize()
            if not math.isfinite(host.item()):
                self.on_bad(what, host.item(), step)


class Trainer:
    def __init__(self, cfg: PretrainConfig, data: str | Path, run: str | Path, device: str | None = None,
                 progress: bool = True, log=print, max_seconds: float | None = None,
                 device_frames: float | None = None):
        """``max_seconds``: stop (resumably) after the step during which this many seconds have passed since now.
        ``device_frames``: bytes of frames that may be held on the device (None: 40% of free GPU memory on CUDA,
        the numpy loader on the CPU; see :class:`WindowBatches`)."""
        self.t0 = time.perf_counter()
        if max_seconds is not None and not max_seconds >= 0:
            raise DynamoError(f"the time limit must be >= 0 seconds, got {max_seconds}")
        self.cfg, self.run, self.log = cfg, Path(run), log
        self.progress, self.max_seconds = progress, max_seconds
        self.store = EpisodeStore(data)
        self.ddp = int(os.environ.get("WORLD_SIZE", "1")) > 1
        if self.ddp and not dist.is_initialized():
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            dist.init_process_group(backend)
        self.rank = dist.get_rank() if self.ddp else 0
        self.world = dist.get_world_size() if self.ddp else 1
        if device is None:
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu"
        try:
            self.device = torch.device(device)
        except RuntimeError:
            raise DynamoError(f"unknown device {device!r} (cpu, cuda, cuda:N)") from None
        if self.device.type == "cuda" and self.device.index is None:
            self.device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        if self.device.type == "cuda":
            if not torch.cuda.is_available():
                raise DynamoError(f"device {device!r}: CUDA is not available on this machine")
            torch.cuda.set_device(self.device)
            torch.backends.cudnn.benchmark = True           # fixed shapes: pick the fastest convolutions once
            torch.set_float32_matmul_precision("high")      # TF32 for what autocast leaves in float32

        from dynamo.ssl import build_objective

        action_dim = self.store.data["action"].shape[1] if self.store.has_action else 0
        torch.manual_seed(cfg.seed)
        self.objective = build_objective(cfg, n_views=self.store.n_views, action_dim=action_dim)
        if cfg.init != "random":
            self._init_encoder(cfg.init)
        if self.ddp and self.device.type == "cuda":
            self.objective = torch.nn.SyncBatchNorm.convert_sync_batchnorm(self.objective)
        self.objective.to(self.device)
        if cfg.channels_last:   # the EMA target too: its weights then share the online ones' layout
            for enc in (self.objective.encoder, getattr(self.objective, "target_encoder", None)):
                if enc is not None:
                    enc.to(memory_format=torch.channels_last)
        if cfg.compile:   # in place: parameter names (checkpoints, encoder.safetensors) stay those of the module
            self.objective.encoder.compile()
        self.model = (
            torch.nn.parallel.DistributedDataParallel(self.objective, device_ids=[self.device] if self.device.type == "cuda" else None)
            if self.ddp else self.objective
        )
        self.opt = self.objective.configure_optimizer(cfg)     # AdamW (fused where it can be); LARS for BYOL / MoCo

        self.train_eps, self.val_eps = split_episodes(self.store.n_episodes, cfg.val_fraction, cfg.seed)
        window = self.objective.window
        segment = cfg.segment_len if getattr(self.objective, "segments", False) else None
        self.windows = WindowBatches(self.store, self.train_eps, window, cfg.batch_size, cfg.seed, self.rank, self.world,
                                     segment=segment, device=self.device, device_frames=device_frames)
        spe = self.windows.steps_per_epoch
        self.total_steps = int(cfg.steps) if cfg.steps else max(1, int(round(cfg.epochs * spe)))
        self.warmup = int(round(cfg.warmup_epochs * spe)) if cfg.steps is None else min(int(round(cfg.warmup_epochs * spe)), self.total_steps // 8)
        self.use_bf16 = cfg.bf16 == "on" or (cfg.bf16 == "auto" and bf16_supported(self.device.type)
                                             and (self.device.type != "cpu" or min(self.store.image_shape) >= 64))
        # auto on the CPU needs 64 px or more: below, ResNet18's last stage is one position per image, its batch
        # norm's statistics nearly vanish over a small batch, and in bf16 step 0's gradient was inf in 4 of 10
        # runs at 16 px (float32: 0 of 10; the quickstart test's flake)
        self.guard = FiniteGuard(self.device, self._non_finite)
        self.step = 0

    def _init_encoder(self, init: str):
        from dynamo.encoders import load_encoder

        src = load_encoder(init)
        missing, unexpected = self.objective.encoder.load_state_dict(src.state_dict(), strict=False)
        if missing or unexpected:
            raise DynamoError(f"{init}: weights do not fit the {self.cfg.arch} encoder (missing {missing[:3]})")
        tgt = getattr(self.objective, "target_encoder", None)
        if tgt is not None:
            tgt.load_state_dict(self.objective.encoder.state_dict())

    def _extra_state(self) -> dict:
        return {"config": self.cfg.to_dict(), "total_steps": self.total_steps}

    def _save_encoder(self):
        from dynamo.encoders import save_encoder

        enc_cfg = dict(self.objective.encoder_config())
        enc_cfg.update(method=self.cfg.method, preset=self.cfg.preset, step=self.step, data=str(self.store.path),
                       image_size=list(self.store.image_shape), n_views=self.store.n_views)
        save_encoder(self.objective.encoder, self.run, enc_cfg)

    @property
    def images_per_step(self) -> int:
        """Encoder images of one step, over all processes (each frame of a segment is encoded once)."""
        return self.windows.segments_per_step * self.windows.segment * self.store.n_views

    def _device_batch(self, batch: dict) -> dict:
        """The batch on the device (a no-op for frames WindowBatches holds there); with channels_last, frames
        (B, T, V, 3, H, W) get NHWC strides, so every image the encoder sees is channels_last."""
        pin = self.device.type == "cuda"
        out = {k: (v.pin_memory() if pin and v.device.type == "cpu" else v).to(self.device, non_blocking=True)
               for k, v in batch.items()}
        if self.cfg.channels_last:
            out["frames"] = channels_last_frames(out["frames"])
        return out

    def _train_step(self, batch: dict) -> tuple[dict, torch.Tensor, float]:
        """One optimiser step on a device batch -> (the objective's outputs, the gradient norm, the lr)."""
        cfg = self.cfg
        lr = cfg.lr * lr_factor(self.step, self.total_steps, self.warmup, cfg.schedule)
        for g in self.opt.param_groups:
            g["lr"] = lr * g.get("lr_scale", 1.0)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.use_bf16):
            out = self.model(batch)
        self.guard.check(out["loss"], self.step)
        self.opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        # the gradient's total norm (logged), clipped to grad_clip when that is set (0: no clipping)
        gnorm = torch.nn.utils.clip_grad_norm_([p for p in self.objective.parameters() if p.requires_grad],
                                               cfg.grad_clip if cfg.grad_clip else float("inf"))
        self.guard.check(gnorm, self.step, what="gradient norm")
        self.opt.step()
        self.step += 1
        self.objective.on_step(self.step, self.total_steps)
        return out, gnorm, lr

    def _non_finite(self, what: str, value: float, step: int):
        last_ck = read_latest(self.run)
        raise DynamoError(
            f"{self.run}: {what} is {value} at step {step}; stopped, the last checkpoint "
            f"({last_ck['dir'] if last_ck else 'none'}) is untouched"
        )

    def _time_is_up(self) -> bool:
        """max_seconds have passed since the trainer was built (under DDP, by rank 0's clock) and steps remain."""
        if self.max_seconds is None or self.step >= self.total_steps:
            return False
        up = time.perf_counter() - self.t0 >= self.max_seconds
        if self.ddp:
            flag = torch.tensor([int(up)], device=self.device)
            dist.broadcast(flag, src=0)
            up = bool(flag.item())
        return up

    def _sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def estimate(self, steps: int = 5, warmup: int = 2) -> dict:
        """Time ``steps`` training steps, loader included, after ``warmup`` untimed ones (compilation, cuDNN
        autotuning), writing nothing. The trainer's weights change: use a throwaway one. Returns seconds per step,
        images per second, and the expected seconds of the whole run and of what its checkpoint leaves."""
        if int(steps) < 1:
            raise DynamoError(f"--estimate needs at least 1 step, got {steps}")
        self.model.train()

        def run(n):
            for _ in range(n):
                self._train_step(self._device_batch(self.windows.load(self.windows.batch(self.step))))
            self.guard.flush()
            self._sync()

        run(int(warmup))
        t = time.perf_counter()
        run(int(steps))
        dt = (time.perf_counter() - t) / int(steps)
        latest = read_latest(self.run)
        done = int(latest["step"]) if latest else 0
        return {"sec_per_step": dt, "images_per_s": self.images_per_step / dt, "images_per_step": self.images_per_step,
                "steps_per_epoch": self.windows.steps_per_epoch, "total_steps": self.total_steps, "done_steps": done,
                "expected_seconds": self.total_steps * dt, "remaining_seconds": max(0, self.total_steps - done) * dt,
                **self._device_info()}

    def _device_info(self) -> dict:
        name = torch.cuda.get_device_name(self.device) if self.device.type == "cuda" else "cpu"
        return {"device": str(self.device), "device_name": name, "bf16": self.use_bf16,
                "frames_on_device": self.windows.on_device}

    def fit(self, resume: bool = False) -> dict:
        """Train to total_steps (or until max_seconds) -> the last logged scalars, plus step, total_steps,
        steps_per_epoch, epochs_done, finished, seconds and images (this call's training loop) and the device."""
        cfg = self.cfg
        main = self.rank == 0
        latest = read_latest(self.run)          # a garbage LATEST stops here, before anything is written
        if resume and latest is None and main:
            self.log(f"{self.run}: no checkpoint to resume (no ckpt/LATEST): starting at step 0")
        if main:
            self.run.mkdir(parents=True, exist_ok=True)
            meta = {"config": cfg.to_dict(), "data": str(self.store.path), "image_size": list(self.store.image_shape),
                    "n_views": self.store.n_views, "train_episodes": self.train_eps.tolist(),
                    "val_episodes": self.val_eps.tolist(), "total_steps": self.total_steps}
            cfg_path = self.run / "config.json"
            if resume and cfg_path.is_file():
                try:
                    old = json.loads(cfg_path.read_text())
                except (json.JSONDecodeError, UnicodeDecodeError) as e:
                    raise DynamoError(f"{cfg_path}: corrupt run config, not JSON ({one_line(e)})") from None
                if not isinstance(old, dict) or not isinstance(old.get("config", {}), dict):
                    raise DynamoError(f"{cfg_path}: not a run config (expected a JSON object with a \"config\" object)")
                old_cfg = {**PretrainConfig().to_dict(), **old.get("config", {})}  # fields added since: defaults
                if old_cfg != meta["config"] or old.get("data") != meta["data"]:
                    raise DynamoError(f"{cfg_path}: the run was started with other settings; resume with the same ones")
            elif not resume and latest is not None:
                raise DynamoError(f"{self.run}: already holds a run (use --resume to continue it, or another --out)")
            write_json(cfg_path, meta)
        if resume and latest is not None:
            state = load_checkpoint(self.run, self.objective, self.opt, self.total_steps)
            self.step = int(state["step"])
            if main:
                self.log(f"resumed {self.run} at step {self.step}/{self.total_steps}")

        tb = tensorboard_writer(self.run / "tb") if main else None   # None without tensorboard: JSON log only
        bar = (progress_bar(self.total_steps, f"pretrain {cfg.method}", initial=self.step)
               if main and self.progress else None)
        logf = open(self.run / "log.jsonl", "a") if main else None
        self.model.train()
        frames_per_step = self.images_per_step
        t_loop, first_step = time.perf_counter(), self.step
        t_last, last = t_loop, {}
        warned = stopped = False
        next_batch = self.windows.load(self.windows.batch(self.step)) if self.step < self.total_steps else None
        while self.step < self.total_steps:
            out, gnorm, lr = self._train_step(self._device_batch(next_batch))
            # prefetch the next batch while the scalars are logged
            next_batch = self.windows.load(self.windows.batch(self.step)) if self.step < self.total_steps else None

            if main and (self.step % cfg.log_every == 0 or self.step == self.total_steps):
                now = time.perf_counter()
                n = self.step - last.get("step", self.step - cfg.log_every)
                fps = frames_per_step * n / max(now - t_last, 1e-9)
                t_last = now
                scalars = {k: float(v.detach()) for k, v in out.items()}
                scalars.update(lr=lr, grad_norm=float(gnorm), frames_per_s=fps)
                last = {"step": self.step, **scalars}
                logf.write(json.dumps(last) + "\n")
                logf.flush()
                if tb is not None:
                    for k, v in scalars.items():
                        tb.add_scalar(f"train/{k}", v, self.step)
                std, dstd = scalars.get("embed_std"), scalars.get("embed_dir_std")
                collapsed = (std is not None and std < cfg.collapse_std) or (dstd is not None and dstd < cfg.collapse_dir_std)
                if collapsed and not warned:
                    warned = True
                    self.log(f"WARNING: representation collapse? at step {self.step} the mean per-dimension embedding "
                             f"std is {std:.2e} (warn < {cfg.collapse_std:g}) and the spread of embedding directions "
                             f"is {dstd if dstd is not None else float('nan'):.3f} (warn < {cfg.collapse_dir_std:g}); "
                             "check the target (stop-gradient / EMA) and the learning rate")
                if bar is not None:
                    bar.set_postfix(loss=f"{scalars['loss']:.4f}", std=f"{std:.3f}" if std is not None else "-",
                                    fps=f"{fps:.0f}")
            if bar is not None:
                bar.update(1)
            if main and (self.step % cfg.ckpt_every == 0 or self.step == self.total_steps):
                self.guard.flush()
                save_checkpoint(self.run, self.step, self.objective, self.opt, self._extra_state())
            if self._time_is_up():
                stopped = True
                break
        self.guard.flush()
        self._sync()
        seconds = time.perf_counter() - t_loop
        if bar is not None:
            bar.close()
        if main:
            if stopped:   # a whole checkpoint of this step, no encoder: the run is unfinished
                if self.step % cfg.ckpt_every:
                    save_checkpoint(self.run, self.step, self.objective, self.opt, self._extra_state())
                self.log(f"stopped at step {self.step}/{self.total_steps} by the time limit; "
                         "rerun with --resume to finish")
            else:
                self._save_encoder()
            if tb is not None:
                tb.close()
            logf.close()
        if self.ddp:
            last["replica_max_diff"] = self._replica_max_diff()
        spe = self.windows.steps_per_epoch
        last.update(step=self.step, total_steps=self.total_steps, steps_per_epoch=spe, epochs_done=self.step / spe,
                    finished=not stopped, seconds=seconds, images=(self.step - first_step) * frames_per_step,
                    **self._device_info())
        return last

    def _replica_max_diff(self) -> float:
        """Largest difference of any parameter between this rank and rank 0 (DDP keeps replicas identical)."""
        flat = torch.cat([p.detach().float().reshape(-1) for p in self.objective.parameters()]).to(self.device)
        ref = flat.clone()
        dist.broadcast(ref, src=0)
        diff = (flat - ref).abs().max()
        dist.all_reduce(diff, op=dist.ReduceOp.MAX)
        return float(diff)


def pretrain(cfg: PretrainConfig, data, run, resume: bool = False, device=None, progress=True, log=print,
             max_seconds: float | None = None, device_frames: float | None = None) -> dict:
    """Train ``cfg`` on the store ``data`` into the run folder ``run`` (see :meth:`Trainer.fit`); one process at a
    time writes a run (its output lock, :func:`dynamo.outputs.output_lock`)."""
    from dynamo.outputs import output_lock

    with output_lock(run, "pretrain"):
        trainer = Trainer(cfg, data, run, device=device, progress=progress, log=log, max_seconds=max_seconds,
                          device_frames=device_frames)
        return trainer.fit(resume=resume)

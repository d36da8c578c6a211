#!/usr/bin/env python3
"""PyTorch reference for `nanotune bench train` / `nanotune bench infer`.

A benchmark tool only: the build and the tests do not use it. It builds the same
PULP-Frontnet 160x32 as nn::FrontnetSpec() (core/nn/model_spec.cc), with the same
module names (features.0..21, flatten, dropout, fc) and PyTorch's default init, and
times it the way apps/nanotune/cmd_bench_nn.cc times nanotune. One JSON object per
run goes to stdout; the parameter and MAC check goes to stderr.

  train: random 0..255 frames from a pool of 64 with fixed labels, one warm-up epoch,
         then --epochs timed epochs of --frames shuffled frames in batches of --batch
         (the last batch may be partial), L1 loss on (x, y, z, phi) averaged over
         batch and outputs with phi wrapped (core/train/pose_loss.cc), Adam with
         PyTorch's defaults (lr 1e-3, as core/train/optimizer.h). Only the parameters
         the method trains (core/nn/finetune_mode.cc) have requires_grad, so autograd
         does the work nanotune does. --bn running (nanotune's default): batch norm
         layers in eval mode (running statistics), dropout active.
  infer: eval mode under torch.inference_mode, 20 warm-up runs, then --seconds.

Usage, with a Python that has PyTorch (not a project dependency; for example
`python3 -m venv ~/torch && ~/torch/bin/pip install torch`):
  ~/torch/bin/python scripts/bench_pytorch.py train --method all
  ~/torch/bin/python scripts/bench_pytorch.py infer
scripts/bench_vs_pytorch.sh runs both sides for every method and level.
compared against
  build/apps/nanotune bench train --method M --batch 32 --threads 2
  build/apps/nanotune bench infer --batch 1 --threads 1
To compare at the AVX2 level, force both down to it:
  ONEDNN_MAX_CPU_ISA=AVX2 ATEN_CPU_CAPABILITY=avx2 ~/torch/bin/python scripts/bench_pytorch.py ...
  NANOTUNE_ISA=avx2 build/apps/nanotune bench ...
--memory-format channels_last (the default) was 10-40% faster than contiguous on
this machine (oneDNN's NHWC convolutions); pass contiguous to see plain NCHW.
On a loaded machine set OMP_WAIT_POLICY=passive for both (docs/performance.md):
with 2 threads, OpenMP spinning while the other thread is descheduled made this
script 4-10x slower here (e.g. 48-130 vs 400-530 frames/s for bn).
"""
import argparse
import json
import math
import os
import sys
import time

import torch
from torch import nn

METHODS = ("all", "bn", "fc", "bias", "bias_fc")
NANOTUNE_FORWARD_MACS = 14_138_880  # shared/docs/DESIGN.md, ModelSpec::ForwardMacs()
NANOTUNE_PARAMETERS = 304_356


class Frontnet(nn.Module):
    """nn::FrontnetSpec(): bias-free convs each followed by BN and ReLU, max-pool after the stem."""

    def __init__(self):
        super().__init__()
        layers = [nn.Conv2d(1, 32, 5, stride=2, padding=2, bias=False), nn.BatchNorm2d(32), nn.ReLU(),
                  nn.MaxPool2d(2, 2)]
        c_in = 32
        for c_out in (32, 64, 128):
            for stride in (2, 1):
                layers += [nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False),
                           nn.BatchNorm2d(c_out), nn.ReLU()]
                c_in = c_out
        self.features = nn.Sequential(*layers)  # features.0 .. features.21, as nanotune's layer names
        self.flatten = nn.Flatten()
        self.dropout = nn.Dropout(0.5)
        self.fc = nn.Linear(128 * 3 * 5, 4)  # x, y, z, phi

    def forward(self, x):
        return self.fc(self.dropout(self.flatten(self.features(x))))


def select_trained(model: nn.Module, method: str) -> list:
    """nn::Trains() in core/nn/finetune_mode.cc; BN gamma is a weight, beta a bias."""
    last_linear = [m for m in model.modules() if isinstance(m, nn.Linear)][-1]
    trained = []
    for module in model.modules():
        for role in ("weight", "bias"):
            p = getattr(module, role, None)
            if not isinstance(p, nn.Parameter):
                continue
            p.requires_grad_({"all": True,
                              "bn": isinstance(module, nn.BatchNorm2d),
                              "fc": module is last_linear,
                              "bias": role == "bias",
                              "bias_fc": role == "bias" or module is last_linear}[method])
            if p.requires_grad:
                trained.append(p)
    return trained


def forward_macs(model: nn.Module) -> int:
    """Conv and Linear multiply-accumulates of one frame, counted from the output shapes."""
    total = [0]

    def hook(module, inputs, output):
        if isinstance(module, nn.Conv2d):
            k = module.kernel_size[0] * module.kernel_size[1]
            total[0] += output.numel() * module.in_channels // module.groups * k
        elif isinstance(module, nn.Linear):
            total[0] += module.in_features * module.out_features

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    with torch.inference_mode():
        model.eval()(torch.zeros(1, 1, 96, 160))
    for h in handles:
        h.remove()
    return total[0]


def pose_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """geometry::TaskLoss (kMeanOverOutputs): mean |pred - target| with phi wrapped to the circle."""
    d = pred - target
    phi = torch.remainder(d[:, 3:] + math.pi, 2 * math.pi) - math.pi
    return torch.cat([d[:, :3], phi], dim=1).abs().mean()


def bench_train(args, model, fmt) -> dict:
    trained = select_trained(model, args.method)
    model.train()
    if args.bn == "running":
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()  # normalise by running statistics; dropout stays in training mode
    optimizer = torch.optim.Adam(trained, lr=1e-3)
    gen = torch.Generator().manual_seed(3)
    pool = torch.randint(0, 256, (64, 1, 96, 160), generator=gen).float().contiguous(memory_format=fmt)
    i = torch.arange(64, dtype=torch.float64)
    labels = torch.stack([1.0 + 0.02 * i, 0.01 * (i - 32), 0.005 * (i % 9), 0.05 * (i - 32)], 1).float()

    def run(epochs):
        frames = 0
        for _ in range(epochs):
            order = torch.randperm(args.frames, generator=gen) % 64
            for begin in range(0, args.frames, args.batch):
                idx = order[begin:begin + args.batch]
                images, targets = pool.index_select(0, idx), labels.index_select(0, idx)
                optimizer.zero_grad(set_to_none=True)
                loss = pose_l1(model(images), targets)
                loss.backward()
                optimizer.step()
                if not math.isfinite(loss.item()):
                    sys.exit("bench_pytorch: the loss diverged")
                frames += idx.numel()
        return frames

    run(1)  # warm-up: allocations, oneDNN primitive caches
    start = time.perf_counter()
    frames = run(args.epochs)
    fps = frames / (time.perf_counter() - start)
    return {"benchmark": "train", "method": args.method, "batch": args.batch, "frames": args.frames,
            "epochs": args.epochs, "threads": args.threads, "batch_norm": args.bn,
            "trained_parameters": sum(p.numel() for p in trained), "frames_per_s": fps, "ms_per_frame": 1e3 / fps}


def bench_infer(args, model, fmt) -> dict:
    model.eval()
    gen = torch.Generator().manual_seed(5)
    images = torch.randint(0, 256, (args.batch, 1, 96, 160), generator=gen).float().contiguous(memory_format=fmt)
    with torch.inference_mode():
        for _ in range(20):
            model(images)
        runs, start, elapsed = 0, time.perf_counter(), 0.0
        while elapsed < args.seconds:
            model(images)
            runs += 1
            elapsed = time.perf_counter() - start
    fps = runs * args.batch / elapsed
    return {"benchmark": "infer", "batch": args.batch, "threads": args.threads, "runs": runs,
            "frames_per_s": fps, "ms_per_frame": 1e3 / fps, "gmac_per_s": NANOTUNE_FORWARD_MACS * fps / 1e9}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="benchmark", required=True)
    train = sub.add_parser("train", help="training throughput, as `nanotune bench train`")
    train.add_argument("--method", choices=METHODS, default="all", help="fine-tuning method (default: all)")
    train.add_argument("--batch", type=int, default=32, help="batch size (default: 32)")
    train.add_argument("--frames", type=int, default=512, help="frames per epoch (default: 512)")
    train.add_argument("--epochs", type=int, default=2, help="timed epochs after one warm-up epoch (default: 2)")
    train.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default: 2)")
    train.add_argument("--bn", choices=("running", "batch"), default="running",
                       help="batch norm while training: running statistics (eval BN) or batch statistics "
                            "(default: running, as nanotune)")
    infer = sub.add_parser("infer", help="inference latency, as `nanotune bench infer`")
    infer.add_argument("--batch", type=int, default=1, help="batch size (default: 1)")
    infer.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default: 1)")
    infer.add_argument("--seconds", type=float, default=3.0, help="measuring time (default: 3)")
    for p in (train, infer):
        p.add_argument("--memory-format", choices=("contiguous", "channels_last"), default="channels_last",
                       help="tensor layout of model and input (default: channels_last, measured faster "
                            "than contiguous here for train and infer at AVX-512 and AVX2)")
    args = parser.parse_args()
    if args.batch < 1 or args.threads < 1 or getattr(args, "frames", 1) < 1 or getattr(args, "epochs", 1) < 1:
        parser.error("--batch, --threads, --frames and --epochs must be >= 1")

    torch.manual_seed(1)
    torch.set_num_threads(args.threads)
    fmt = torch.channels_last if args.memory_format == "channels_last" else torch.contiguous_format
    model = Frontnet()
    params, macs = sum(p.numel() for p in model.parameters()), forward_macs(model)
    print(f"bench_pytorch: {params:,} parameters (nanotune {NANOTUNE_PARAMETERS:,}), forward {macs:,} MACs/frame "
          f"(nanotune {NANOTUNE_FORWARD_MACS:,})", file=sys.stderr)
    if params != NANOTUNE_PARAMETERS or macs != NANOTUNE_FORWARD_MACS:
        sys.exit("bench_pytorch: the network does not match nanotune's Frontnet")
    model = model.to(memory_format=fmt)
    out = (bench_train if args.benchmark == "train" else bench_infer)(args, model, fmt)
    out.update({"framework": "pytorch", "torch_version": torch.__version__,
                "cpu_capability": torch.backends.cpu.get_cpu_capability(), "memory_format": args.memory_format,
                "parameters": params, "forward_mmac_per_frame": macs / 1e6})
    out["load_average_1min"] = os.getloadavg()[0]  # figures taken under load are not comparable
    for var in ("ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY", "OMP_WAIT_POLICY"):
        if var in os.environ:
            out[var] = os.environ[var]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""PyTorch reference for `panodecomp bench nets`: the same U-Net (32-64-128-256 + 256
bottleneck, two 3x3 conv + LeakyReLU(0.01) per level, 2x2 max-pool down, nearest 2x +
3x3 conv up, skip concatenation [skip, up], 1x1 output conv; 5.68 M parameters, 60.7 GFLOP
per 256x512 image) on the CPU in channels_last, timed the same way:

- forward ms at 256x512, batch 1 and 4 (inference mode),
- training step ms (forward + L1 + backward + Adam) at 128x256 batch 4 and 256x512 batch 1,
- achieved GFLOP/s (FLOPs from the architecture; a training step counts 3 x forward),
- the fraction of the machine's sgemm peak measured here (a 2048^3 torch.mm).

With --bf16 the same cases run under bf16 autocast (`torch.autocast("cpu",
dtype=torch.bfloat16)`: oneDNN bf16 convolutions, on AMX where the CPU has it; fp32 master
weights and Adam) and the keys carry a `_bf16` suffix (`forward_ms_256x512_b1_bf16`, ...),
as `panodecomp bench nets` prints them for pano-nn.

PyTorch is installed by the user (`pip install torch`); it is not a dependency of the
project. Threads: --threads, else RAYON_NUM_THREADS, else all CPUs (as the Rust side).

Usage: python3 benches/torch_unet.py [--json] [--reps N] [--threads N]
       [--padding panorama|zeros] [--quick] [--bf16]
"""

import argparse
import json
import os
import statistics
import sys
import time


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--reps", type=int, default=5, help="timed repetitions per case")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument(
        "--padding",
        choices=["panorama", "zeros"],
        default="panorama",
        help="panorama: circular columns + replicated rows (as pano-nn); "
        "zeros: the conv's built-in zero padding (PyTorch's fastest path)",
    )
    p.add_argument("--quick", action="store_true", help="skip the batch-4 forward")
    p.add_argument(
        "--bf16", action="store_true", help="bf16 autocast; keys get a _bf16 suffix"
    )
    return p.parse_args()


def main():
    args = parse_args()
    try:
        import torch
        import torch.nn as nn
        import torch.nn.functional as F
    except ImportError:
        print("PyTorch is not installed: pip install torch", file=sys.stderr)
        return 2

    threads = args.threads or int(os.environ.get("RAYON_NUM_THREADS", os.cpu_count() or 1))
    torch.set_num_threads(threads)
    torch.manual_seed(0)

    class PanoConv(nn.Module):
        """3x3 (or 1x1) conv with panorama or zero padding, optional LeakyReLU."""

        def __init__(self, cin, cout, k, act=True):
            super().__init__()
            self.p = k // 2
            zeros = args.padding == "zeros"
            self.conv = nn.Conv2d(cin, cout, k, padding=self.p if zeros else 0)
            self.pano = not zeros and self.p > 0
            self.act = act

        def forward(self, x):
            if self.pano:
                x = F.pad(x, (self.p, self.p, 0, 0), mode="circular")
                x = F.pad(x, (0, 0, self.p, self.p), mode="replicate")
            x = self.conv(x)
            return F.leaky_relu(x, 0.01) if self.act else x

    class UNet(nn.Module):
        def __init__(self, cin=3, cout=3, chans=(32, 64, 128, 256), mid=256):
            super().__init__()
            self.enc = nn.ModuleList()
            c = cin
            for ch in chans:
                self.enc.append(nn.Sequential(PanoConv(c, ch, 3), PanoConv(ch, ch, 3)))
                c = ch
            self.mid = nn.Sequential(PanoConv(c, mid, 3), PanoConv(mid, mid, 3))
            self.up = nn.ModuleList()
            self.dec = nn.ModuleList()
            prev = mid
            for ch in reversed(chans):
                self.up.append(PanoConv(prev, ch, 3))
                self.dec.append(nn.Sequential(PanoConv(2 * ch, ch, 3), PanoConv(ch, ch, 3)))
                prev = ch
            self.out = PanoConv(prev, cout, 1, act=False)
            self.chans, self.mid_c, self.cin, self.cout = chans, mid, cin, cout

        def forward(self, x):
            skips = []
            for blk in self.enc:
                x = blk(x)
                skips.append(x)
                x = F.max_pool2d(x, 2)
            x = self.mid(x)
            for up, dec, skip in zip(self.up, self.dec, reversed(skips)):
                x = up(F.interpolate(x, scale_factor=2, mode="nearest"))
                x = dec(torch.cat([skip, x], dim=1))
            return self.out(x)

        def forward_flops(self, h, w):
            convs = []
            c = self.cin
            for i, ch in enumerate(self.chans):
                px = (h >> i) * (w >> i)
                convs += [(c, ch, 3, px), (ch, ch, 3, px)]
                c = ch
            n = len(self.chans)
            px = (h >> n) * (w >> n)
            convs += [(c, self.mid_c, 3, px), (self.mid_c, self.mid_c, 3, px)]
            prev = self.mid_c
            for i in reversed(range(n)):
                ch = self.chans[i]
                px = (h >> i) * (w >> i)
                convs += [(prev, ch, 3, px), (2 * ch, ch, 3, px), (ch, ch, 3, px)]
                prev = ch
            convs.append((prev, self.cout, 1, h * w))
            return sum(2 * ci * co * k * k * p for ci, co, k, p in convs)

    def median_ms(fn, reps):
        fn()
        times = []
        for _ in range(max(reps, 1)):
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(times)

    def gemm_peak(n=2048, reps=4):
        a = torch.ones(n, n)
        b = torch.full((n, n), 0.5)
        best = float("inf")
        for _ in range(reps + 1):
            t0 = time.perf_counter()
            torch.mm(a, b)
            best = min(best, time.perf_counter() - t0)
        return 2 * n**3 / best / 1e9

    def load_avg():
        try:
            return " ".join(open("/proc/loadavg").read().split()[:3])
        except OSError:
            return "unknown"

    cl = torch.channels_last
    load_start = load_avg()
    peak = gemm_peak()

    model = UNet().to(memory_format=cl)
    params = sum(p.numel() for p in model.parameters())
    gflop = model.forward_flops(256, 512) / 1e9

    def autocast():
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16)

    def time_forward(n, h, w):
        x = torch.rand(n, 3, h, w).to(memory_format=cl)
        with torch.inference_mode(), autocast():
            return median_ms(lambda: model(x), args.reps)

    def time_train(n, h, w):
        net = UNet().to(memory_format=cl)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        x = torch.rand(n, 3, h, w).to(memory_format=cl)
        t = torch.rand(n, 3, h, w).to(memory_format=cl)

        def step():
            opt.zero_grad(set_to_none=True)
            with autocast():
                loss = (net(x) - t).abs().mean()
            loss.backward()
            opt.step()

        return median_ms(step, args.reps)

    f1 = time_forward(1, 256, 512)
    f4 = None if args.quick else time_forward(4, 256, 512)
    t4 = time_train(4, 128, 256)
    t1 = time_train(1, 256, 512)
    g_small = model.forward_flops(128, 256) / 1e9
    fwd1 = gflop / (f1 / 1e3)
    tr1 = 3 * gflop / (t1 / 1e3)
    report = {
        "framework": f"pytorch {torch.__version__} channels_last ({args.padding} padding)",
        "threads": threads,
        "gemm_peak_gflops": peak,
        "load_avg_start": load_start,
        "load_avg_end": load_avg(),
        "reps": args.reps,
        "name": "unet-32-64-128-256",
        "params": params,
        "gflop_forward_256x512": gflop,
        "forward_ms_256x512_b1": f1,
        "forward_ms_256x512_b4": f4,
        "train_step_ms_128x256_b4": t4,
        "train_step_ms_256x512_b1": t1,
        "forward_gflops_256x512_b1": fwd1,
        "forward_gflops_256x512_b4": None if f4 is None else 4 * gflop / (f4 / 1e3),
        "train_gflops_128x256_b4": 3 * 4 * g_small / (t4 / 1e3),
        "train_gflops_256x512_b1": tr1,
        "forward_peak_fraction_256x512_b1": fwd1 / peak,
        "train_peak_fraction_256x512_b1": tr1 / peak,
        "flop_note": "forward FLOPs = 2 x conv multiply-adds from the architecture; "
        "a training step counts 3 x forward",
    }
    if args.bf16:
        report["framework"] += ", bf16 autocast"
        timed = [
            "forward_ms_256x512_b1",
            "forward_ms_256x512_b4",
            "train_step_ms_128x256_b4",
            "train_step_ms_256x512_b1",
            "forward_gflops_256x512_b1",
        ]
        for key in timed:
            report[key + "_bf16"] = report.pop(key)
        report["bf16_path"] = "onednn (amx)" if "amx" in open_cpuinfo() else "onednn"
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"{report['framework']}: {threads} threads, sgemm peak {peak:.0f} GFLOP/s, "
            f"load {load_start} -> {report['load_avg_end']}"
        )
        print(f"params {params / 1e6:.2f} M, {gflop:.1f} GFLOP per 256x512 forward")
        sfx = " bf16" if args.bf16 else ""
        print(f"(times{sfx})")
        print(f"forward 256x512 b1      {f1:8.1f} ms  ({fwd1:.1f} GFLOP/s, {100 * fwd1 / peak:.0f}% of peak)")
        if f4 is not None:
            print(f"forward 256x512 b4      {f4:8.1f} ms")
        print(f"train step 128x256 b4   {t4:8.1f} ms")
        print(f"train step 256x512 b1   {t1:8.1f} ms  ({tr1:.1f} GFLOP/s)")
    return 0


def open_cpuinfo():
    try:
        return open("/proc/cpuinfo").read()
    except OSError:
        return ""


if __name__ == "__main__":
    sys.exit(main())

"""The HDP PointNet's training pass (forward + backward): three ways to get the same gradients.

    OMP_NUM_THREADS=1 python benchmarks/bench_pointnet.py
    python benchmarks/bench_pointnet.py --device cuda     # on a GPU

The paper's encoder (shared per-point layers 64-128-256, max-pool), batch 256, at 256 points
and at the paper's 1024 points per cloud (its task table), ``loss = (pooled * g).sum()``:

- ``dense autograd``: the obvious ``point_mlp(points).amax(1)``, autograd through every point;
- ``argmax rows``: winners found without a graph, autograd through the c_L winning rows
  (:meth:`~torchrl_hdp.nets.PointNetEncoder._max_pool_through_argmax`, the path vmap and
  compiled graphs take);
- ``distinct winners``: the default training path
  (:meth:`~torchrl_hdp.nets.PointNetEncoder._max_pool_through_winners`): the lower layers
  on each cloud's distinct winners only and an ``embedding_bag`` backward for the last layer.

Timed interleaved (repeats × the three), median (min–max) ms, the speed-up over dense
autograd, and the largest gradient difference from it (relative to the gradient's max).
Writes ``benchmarks/results/pointnet.md`` (``--quick``: small sizes, prints only).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

try:
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    from common import header, write_result

from torchrl_hdp.nets import PointNetEncoder


def measure(
    batch: int, n_points: int, repeats: int, device: str = "cpu"
) -> dict[str, dict[str, float]]:
    """Per path: ``ms`` (median, min, max) and ``grad_err`` against dense autograd.

    Example:
        >>> measure(4, 16, 1)["distinct winners"]["grad_err"] < 1e-4
        True
    """
    torch.manual_seed(0)
    enc = PointNetEncoder(in_channels=6).to(device)
    params = list(enc.point_mlp.parameters())
    g = torch.Generator().manual_seed(1)
    # two frames of the same surface points, as the Tilt/robomimic clouds are
    base = torch.rand(batch, n_points, 3, generator=g) * 0.1
    points = torch.cat([base, base + 0.002 * torch.randn(base.shape, generator=g)], dim=-1)
    points, weight = points.to(device), torch.randn(batch, 256, generator=g).to(device)

    def sync() -> None:  # so a wall-clock interval covers a GPU's queued work
        if points.is_cuda:
            torch.cuda.synchronize(points.device)
    paths = {
        "dense autograd": lambda: enc.point_mlp(points).amax(dim=1),
        "argmax rows": lambda: enc._max_pool_through_argmax(points),
        "distinct winners": lambda: enc._max_pool_through_winners(points),
    }

    def grads(path) -> list[torch.Tensor]:
        return list(torch.autograd.grad((path() * weight).sum(), params))

    ref = grads(paths["dense autograd"])
    with torch.no_grad():  # exact float32 ties: amax splits those, the other paths pick one
        h = enc.point_mlp(points)
        ties = int(((h == h.amax(dim=1, keepdim=True)).sum(dim=1) > 1).sum())
    times: dict[str, list[float]] = {name: [] for name in paths}
    for path in paths.values():  # warm-up
        grads(path)
    for _ in range(repeats):
        for name, path in paths.items():
            sync()
            t0 = time.perf_counter()
            grads(path)
            sync()
            times[name].append((time.perf_counter() - t0) * 1e3)
    out = {}
    for name, path in paths.items():
        err = max(float((a - b).abs().max() / b.abs().max()) for a, b in zip(grads(path), ref))
        t = times[name]
        out[name] = {"ms": (statistics.median(t), min(t), max(t)), "grad_err": err,
                     "tied_channels": ties}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, print only")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:N")
    args = parser.parse_args()
    sizes = [(8, 32)] if args.quick else [(256, 256), (256, 1024)]
    repeats = 1 if args.quick else args.repeats
    title = "PointNet training pass (forward + backward)"
    if args.device != "cpu":
        title += f" on {torch.cuda.get_device_name(args.device)}"
    lines = [header(title),
             "The paper's encoder (per-point layers 64-128-256, max-pool), "
             f"{repeats} repeats, interleaved; gradient error = max |Δgrad| / max |grad| "
             "against dense autograd, over the layers' weights and biases; tied channels = "
             "(cloud, channel) pairs whose max two points reach in exactly the same float32 "
             "value, where amax splits the gradient and the other two paths give it to one "
             "point (the only place they differ beyond rounding).", "",
             "| batch × points | path | ms, median (min–max) | vs dense autograd | "
             "gradient error | tied channels |", "|---|---|---|---|---|---|"]
    for batch, n_points in sizes:
        res = measure(batch, n_points, repeats, args.device)
        dense = res["dense autograd"]["ms"][0]
        for name, r in res.items():
            ms = r["ms"]
            lines.append(f"| {batch} × {n_points} | {name} | {ms[0]:.1f} ({ms[1]:.1f}–"
                         f"{ms[2]:.1f}) | {dense / ms[0]:.2f}× | {r['grad_err']:.1e} | "
                         f"{r['tied_channels']} of {batch * 256} |")
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if args.quick:
        print(text)
    else:
        print(write_result("pointnet" if args.device == "cpu" else "pointnet_gpu", text))


if __name__ == "__main__":
    main()

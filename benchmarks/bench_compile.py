"""torch.compile on CPU for the Actor's batch-1 denoising call: does it help, and by how much?

    OMP_NUM_THREADS=1 python benchmarks/bench_compile.py

One ε-network call of the paper-size Push-T Actor (UNet1D (128, 256, 512), T_p = 16, batch 1,
``torch.no_grad``), four ways, timed interleaved: the plain module (what a diffusers loop
calls), ``torch.compile`` of it (inductor, default mode), our sampling path
(:meth:`~torchrl_hdp.nets.UNet1D.prepare`: the condition's FiLM terms once per call, the
convolutions as GEMMs on time-major activations) and ``torch.compile`` of that prepared
callable. Reports median (min–max) ms, the one-off compile time, and the largest difference
from the plain module's output. An HDPPolicy call makes 10 such calls (DDPM 10). Writes
``benchmarks/results/compile.md`` (``--quick``: tiny UNet, prints only).
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict import TensorDict

try:
    from benchmarks.common import header, time_call, write_result
except ImportError:  # run as a script
    from common import header, time_call, write_result

from torchrl_hdp.modules import Actor


def measure(quick: bool = False, repeats: int = 20) -> dict[str, dict[str, float]]:
    """Per variant: ``ms`` (median, min, max), ``compile_s`` and ``max_err`` vs the plain module.

    Example:
        >>> measure(quick=True, repeats=2)["prepared"]["max_err"] < 1e-4  # doctest: +SKIP
        True
    """
    torch.manual_seed(0)
    actor = Actor(20, 2, 3, 2, 16, down_dims=(16, 32) if quick else (128, 256, 512),
                  num_diffusion_steps=10).eval()
    net = actor.denoiser
    g = torch.Generator().manual_seed(1)
    x = torch.randn(1, 16, 2, generator=g)
    k = torch.full((1,), 5, dtype=torch.long)
    out: dict[str, dict[str, float]] = {}
    with torch.no_grad():
        td = TensorDict({"observation": torch.randn(1, 2, 20, generator=g),
                         "objective_contact": torch.randn(1, 3, generator=g)}, [1])
        _, cond = actor.condition_from(td)
        ref = net(x, k, cond)
        prepared = net.prepare(cond, range(10), 10)
        fns = {"plain module": lambda: net(x, k, cond), "prepared": lambda: prepared(x, k)}
        for name, base in (("plain module, torch.compile", net),
                           ("prepared, torch.compile", prepared)):
            t0 = time.perf_counter()
            compiled = torch.compile(base)
            if base is net:
                compiled(x, k, cond)
                fns[name] = lambda c=compiled: c(x, k, cond)
            else:
                compiled(x, k)
                fns[name] = lambda c=compiled: c(x, k)
            out[name] = {"compile_s": time.perf_counter() - t0}
        for name, fn in fns.items():
            out.setdefault(name, {"compile_s": 0.0})
            out[name]["max_err"] = float((fn() - ref).abs().max())
        # interleaved: one call of each per round, so load changes hit all four alike
        samples: dict[str, list[float]] = {n: [] for n in fns}
        for _ in range(repeats):
            for name, fn in fns.items():
                samples[name].append(time_call(fn, repeats=1, warmup=0)[0])
    for name, ms in samples.items():
        ms.sort()
        out[name]["ms"] = (ms[len(ms) // 2], ms[0], ms[-1])
    order = ("plain module", "plain module, torch.compile", "prepared", "prepared, torch.compile")
    return {name: out[name] for name in order}


def report(res: dict[str, dict[str, float]], quick: bool) -> str:
    """The markdown section for :func:`measure`'s result."""
    md = header("torch.compile on CPU: one Actor denoising call, batch 1 (bench_compile)")
    md += ("- Push-T Actor " + ("(tiny UNet, --quick)" if quick else "UNet1D (128, 256, 512)")
           + ", T_p 16, batch 1, `torch.no_grad`, inductor default mode; the four variants "
           "timed interleaved; compile s is the first call's, with whatever inductor cache the "
           "machine holds (a cold compile of the prepared callable took 73 s on the 2-core dev "
           "machine)\n\n")
    md += "| variant | ms per call, median (min–max) | compile s | max abs diff vs plain |\n"
    md += "|---|---|---|---|\n"
    base = res["plain module"]["ms"][0]
    for name, r in res.items():
        med, lo, hi = r["ms"]
        md += (f"| {name} | {med:.2f} ({lo:.2f}–{hi:.2f}), {base / med:.2f}× the plain module "
               f"| {r['compile_s']:.1f} | {r['max_err']:.1e} |\n")
    return md


def main() -> None:
    """Run and write ``benchmarks/results/compile.md``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="tiny UNet, print only")
    args = parser.parse_args()
    res = measure(args.quick, 3 if args.quick else args.repeats)
    md = report(res, args.quick)
    print(md if args.quick else write_result("compile", md).read_text())


if __name__ == "__main__":
    main()

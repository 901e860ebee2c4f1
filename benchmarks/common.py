"""Shared helpers for the benchmark scripts: timing with repeats, the machine line, output."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import torch

from torchrl_hdp._io import atomic_path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def time_call(fn: Callable[[], object], repeats: int = 20, warmup: int = 3) -> tuple[float, ...]:
    """(median, min, max) wall time of ``fn()`` in milliseconds over ``repeats`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times), max(times)


def optimiser_step(loss_fn: Callable[[object], object], optimiser: torch.optim.Optimizer,
                   batch: object) -> torch.Tensor:
    """One training step: zero the gradients, the sum of ``loss_fn(batch)``'s ``loss_*``
    entries, its backward, the optimiser's step; returns that sum, detached.

    >>> w = torch.nn.Parameter(torch.tensor([2.0]))
    >>> opt = torch.optim.SGD([w], lr=0.5)
    >>> float(optimiser_step(lambda b: {"loss_a": (w * b).sum(), "q": w}, opt, torch.ones(1)))
    2.0
    >>> float(w)  # 2 - 0.5 * d(w)/dw
    1.5
    """
    optimiser.zero_grad(set_to_none=True)
    out = loss_fn(batch)
    loss = sum(v for k, v in out.items() if k.startswith("loss_"))
    loss.backward()
    optimiser.step()
    return loss.detach()


def machine_line() -> str:
    """One line naming the machine, torch version and thread count."""
    cpu = platform.processor() or "unknown CPU"
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    return (
        f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, torch threads {torch.get_num_threads()}, "
        f"python {platform.python_version()}"
    )


def header(title: str) -> str:
    """Markdown heading with the date, the machine and the exact command."""
    cmd = "python " + " ".join([Path(sys.argv[0]).as_posix().split("/work/main/")[-1]]
                               + sys.argv[1:])
    return (
        f"## {title}\n\n- date: {_dt.date.today().isoformat()}\n- machine: {machine_line()}\n"
        f"- command: `{cmd}`\n\n"
    )


def write_result(name: str, markdown: str) -> Path:
    """Write ``benchmarks/results/<name>.md`` atomically (temp file, then rename)."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.md"
    with atomic_path(path) as tmp:  # the library's one atomic write (0644, like any file)
        tmp.write_text(markdown)
    return path


def md_table(columns: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    """The lines of a markdown table: header, separator, one line per row of formatted cells."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]


def md_row(*cells: object) -> str:
    """One markdown table line, newline included: ``md_row("a", 1)`` is ``"| a | 1 |\\n"``."""
    return "| " + " | ".join(str(c) for c in cells) + " |\n"


def paired_diff(c: dict, *, p: bool = False) -> str:
    """A :func:`~torchrl_hdp.eval.stats.paired_comparison`'s A − B with its standard error,
    ``"+0.012 ± 0.031"``; with ``p`` the sign test's p-value after a comma (``", 0.4"``)."""
    cell = f"{c['mean_diff']:+.3f} ± {c['se']:.3f}"
    return f"{cell}, {c['sign_p']:.3g}" if p else cell


def raw_results(folder: Path) -> list[dict]:
    """Every ``*.json`` raw result in ``folder``, in name order (none if it does not exist)."""
    return [json.loads(p.read_text()) for p in sorted(Path(folder).glob("*.json"))]


def per_run_and_pooled(rows: list[dict], name_key: str = "run") -> list[tuple[str, list[dict]]]:
    """Table groups: each row alone (named by ``row[name_key]``), then all of them pooled when
    there are several.

    Example:
        >>> [n for n, _ in per_run_and_pooled([{"run": "a"}, {"run": "b"}])]
        ['a', 'b', 'pooled (2 runs)']
    """
    groups = [(str(r[name_key]), [r]) for r in rows]
    if len(rows) > 1:
        groups.append((f"pooled ({len(rows)} runs)", rows))
    return groups


def paired_cells(
    c: dict, *, means: str = "ab", per_run: bool = False, record: bool = True
) -> list[str]:
    """The cells a results table gives one paired comparison ``c``: the means (``means="ab"``:
    A's then B's, ``"ba"``: B's then A's, ``""``: none), A − B ± s.e., the per-run differences
    (``per_run``), wins / ties / losses (``record``) and the sign test's p."""
    mean = {"a": f"{c['mean_a']:.3f}", "b": f"{c['mean_b']:.3f}"}
    cells = [mean[m] for m in means] + [paired_diff(c)]
    if per_run:
        cells.append(", ".join(f"{d:+.3f}" for d in c["per_run_diff"]))
    if record:
        cells.append(f"{c['wins']} / {c['ties']} / {c['losses']}")
    return cells + [f"{c['sign_p']:.3g}"]


def fmt(t: tuple[float, ...]) -> str:
    """'median (min–max)' in ms."""
    return f"{t[0]:.1f} ({t[1]:.1f}–{t[2]:.1f})"


def count_flops(fn: Callable[[], object]) -> int:
    """Matmul/convolution FLOPs of one ``fn()`` call, forward and backward, as torch counts them.

    Uses torch's own per-op formulas (``torch.utils.flop_counter.flop_registry``) under a
    dispatch mode. ``FlopCounterMode`` itself cannot count a TorchRL loss: its module
    tracker looks every submodule up in a weak set, and a loss's ``TensorDictParams`` (an
    nn.Module that is a TensorDict) raises on that ("Converting a tensordict to boolean
    value is not permitted").
    """
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils._pytree import tree_map
    from torch.utils.flop_counter import flop_registry

    def shape(x: object) -> object:
        return x.shape if isinstance(x, torch.Tensor) else x

    class _Count(TorchDispatchMode):
        total = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            out = func(*args, **kwargs)
            formula = flop_registry.get(func._overloadpacket)
            if formula is not None:
                self.total += formula(*tree_map(shape, args), **tree_map(shape, kwargs),
                                      out_val=tree_map(shape, out))
            return out

    with _Count() as mode:
        fn()
    return int(mode.total)

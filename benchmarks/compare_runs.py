"""Are two training runs the same? Per-step losses (every CSV log), eval.json, and the datasets.

    python benchmarks/compare_runs.py BEFORE_RUN AFTER_RUN [--data BEFORE_DATA AFTER_DATA]
        [--name NAME]

Every scalar CSV under ``<run>/logs`` must be byte-identical (the same steps, the same losses
to the last digit); ``eval.json`` must be equal except its wall-clock entries
(``train_seconds``, ``eval_seconds``); keys only one side has are listed. ``--data`` compares
two dataset folders file by file (episodes, clouds, ``meta.json``). Exits 1 when anything
differs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

TIMING = ("train_seconds", "eval_seconds")


def compare_logs(a: Path, b: Path) -> list[str]:
    """The CSV logs that differ between run folders ``a`` and ``b`` (or exist in one only).

    Example:
        >>> import tempfile
        >>> compare_logs(Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp()))
        []
    """
    names = {p.relative_to(a / "logs") for p in (a / "logs").rglob("*.csv")}
    names |= {p.relative_to(b / "logs") for p in (b / "logs").rglob("*.csv")}
    return sorted(str(n) for n in names
                  if not (a / "logs" / n).exists() or not (b / "logs" / n).exists()
                  or (a / "logs" / n).read_bytes() != (b / "logs" / n).read_bytes())


def compare_eval(a: Path, b: Path) -> tuple[list[str], list[str]]:
    """``(keys whose values differ, keys only one side has)`` of two ``eval.json`` files,
    wall-clock entries left out.

    Example:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> _ = (d / "a.json").write_text('{"score": 0.5, "train_seconds": 3}')
        >>> _ = (d / "b.json").write_text('{"score": 0.5, "train_seconds": 4, "demos": 2}')
        >>> compare_eval(d / "a.json", d / "b.json")
        ([], ['demos (after only)'])
    """
    x, y = json.loads(a.read_text()), json.loads(b.read_text())
    for d in (x, y):
        for k in TIMING:
            d.pop(k, None)
    differ = sorted(k for k in set(x) & set(y) if x[k] != y[k])
    only = sorted([f"{k} (before only)" for k in set(x) - set(y)]
                  + [f"{k} (after only)" for k in set(y) - set(x)])
    return differ, only


def compare_data(a: Path, b: Path) -> list[str]:
    """Files that differ between dataset folders ``a`` and ``b`` (the attempts log's wall
    seconds and the folder locks left out).

    Example:
        >>> import tempfile
        >>> compare_data(Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp()))
        []
    """
    def files(root: Path) -> dict[str, Path]:
        return {p.relative_to(root).as_posix(): p for p in root.rglob("*")
                if p.is_file() and not p.name.endswith(".lock")}

    fa, fb = files(a), files(b)
    out = []
    for name in sorted(set(fa) | set(fb)):
        if name not in fa or name not in fb:
            out.append(f"{name} (one side only)")
        elif name == "attempts.jsonl":
            strip = [[{k: v for k, v in json.loads(line).items() if k != "seconds"}
                      for line in p.read_text().splitlines()] for p in (fa[name], fb[name])]
            if strip[0] != strip[1]:
                out.append(name)
        elif fa[name].read_bytes() != fb[name].read_bytes():
            out.append(name)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--data", nargs=2, default=None, metavar=("BEFORE_DATA", "AFTER_DATA"))
    p.add_argument("--name", default=None, help="the row's name (default: AFTER's folder)")
    a = p.parse_args(argv)
    before, after = Path(a.before), Path(a.after)
    logs = compare_logs(before, after)
    differ, only = compare_eval(before / "eval.json", after / "eval.json")
    data = compare_data(Path(a.data[0]), Path(a.data[1])) if a.data else []
    n_csv = len(list((before / "logs").rglob("*.csv")))
    n_rows = sum(len(f.read_text().splitlines()) for f in (before / "logs").rglob("*.csv"))
    same = not logs and not differ and not data
    row = (f"| {a.name or after.name} | {n_csv} CSVs, {n_rows} rows: "
           f"{'identical' if not logs else 'DIFFER: ' + ', '.join(logs)} | "
           f"{'equal' if not differ else 'DIFFER: ' + ', '.join(differ)}"
           f"{' (added: ' + ', '.join(only) + ')' if only else ''} | "
           f"{'-' if not a.data else ('identical' if not data else 'DIFFER: ' + ', '.join(data))}"
           f" |")
    print(row)  # a row of benchmarks/results/refactor_equivalence.md's table
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

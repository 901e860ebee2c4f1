"""Run the benchmark scripts and rebuild benchmarks/RESULTS.md from benchmarks/results/*.md.

    python -m benchmarks.run                 # run every benchmark, then rebuild RESULTS.md
    python -m benchmarks.run --only modules  # one benchmark
    python -m benchmarks.run --skip tilt     # every benchmark but one
    python -m benchmarks.run --speed         # the speed set (modules, peers, trainstep,
                                             # planning latency) in one run
    python -m benchmarks.run --collect       # only rebuild RESULTS.md from the saved pages

Each script writes its own page (with date, machine, thread count and the exact
command) to ``benchmarks/results/<name>.md``; RESULTS.md is the pages of
``INLINED`` in that order, each shifted to one ``## `` section, after a
"Targets at a glance" table drawn from them, and then a list of links to the
other pages. The pages are the source of truth: to change RESULTS.md, edit the
page (or rerun its script), then ``python -m benchmarks.run --collect``;
``tests/test_benchmarks_run.py`` fails when the two disagree. Links in a page are
relative to ``results/``; :func:`render` rebases them for RESULTS.md. The
machines are shared and noisy: every speed figure is a median (min–max) of
repeats, and comparisons are ratios measured side by side in one run.
"""

from __future__ import annotations

import argparse
import posixpath
import re
import subprocess
import sys
import time
from pathlib import Path

from torchrl_hdp._io import atomic_path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
# The pages RESULTS.md inlines, in its order; every other page is only linked at the end.
INLINED = ["modules", "planning", "peers", "peers_lerobot", "trainstep", "objectives",
           "pointnet", "eval", "scaling", "ddp", "profiles", "data", "pusht_env",
           "pusht_expert", "study", "train_pusht", "robosuite_env", "train_robomimic", "tilt",
           "train_tilt", "train_movet", "prompts_movet", "movet_experts", "compile", "prompts",
           "robosuite_experts", "suite_run"]
SCRIPTS = {"modules": "bench_modules.py", "peers": "bench_peers.py",
           "objectives": "bench_objectives.py", "pointnet": "bench_pointnet.py",
           "data": "bench_data.py", "pusht_env": "bench_pusht.py",
           "robosuite_env": "bench_robosuite.py", "scaling": "bench_scaling.py",
           "eval": "bench_eval.py", "ddp": "bench_ddp.py", "profiles": "bench_profiles.py",
           "tilt": "bench_tilt.py", "planning": "bench_planning.py",
           "trainstep": "bench_trainstep.py"}
#: arguments a script runs with in the suite (the rest: its defaults)
ARGS = {"planning": ["--compile"], "trainstep": ["--repeats", "11"]}
#: the speed issue's set: one suite run gives all its numbers together
SPEED = ["modules", "peers", "trainstep", "planning"]
HEAD = ("# Benchmark results\n\n"
        "Written by `python -m benchmarks.run` from `benchmarks/results/*.md`; each "
        "section names the command, machine, thread count and date that produced it.\n")
_LINK = re.compile(r"\]\(([^)\s]+)\)")


def targets_table(texts: dict[str, str]) -> str:
    """Every table row that states a target (a cell starting with ≤/≥) and a yes/no verdict."""
    rows = []
    for name, text in texts.items():
        for line in text.splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            for i, cell in enumerate(cells[:-1]):
                if cell[:1] in "≤≥" and cells[i + 1] in ("yes", "no"):
                    rows.append(f"| {name} | {cells[0]} | {cell} | {cells[i + 1]} |")
                    break
    if not rows:
        return ""
    return ("## Targets at a glance\n\nCollected from the tables below (each row names its "
            "benchmark; the numbers are in that section).\n\n"
            "| benchmark | measurement | target | met |\n|---|---|---|---|\n"
            + "\n".join(rows) + "\n")


def rebase_link(target: str, folder: str = "results") -> str:
    """A page's link as seen from RESULTS.md: ``study.md`` -> ``results/study.md``."""
    if re.match(r"[a-z]+:|#|/", target):  # URLs, anchors and absolute paths stay
        return target
    return posixpath.normpath(posixpath.join(folder, target))


def as_section(text: str) -> str:
    """A page as one ``## `` section of RESULTS.md: headings shifted, links rebased."""
    lines = text.strip().splitlines()
    fence, heads = False, []
    for i, line in enumerate(lines):  # headings outside code blocks
        fence ^= line.startswith("```")
        if not fence and line.startswith("#"):
            heads.append(i)
    top = min((len(lines[i]) - len(lines[i].lstrip("#")) for i in heads), default=2)
    shift = "#" * max(0, 2 - top)  # a page whose title is `# ` moves down one level
    for i in heads:
        lines[i] = shift + lines[i]
    body = "\n".join(lines) + "\n"
    return _LINK.sub(lambda m: f"]({rebase_link(m.group(1))})", body)


def title(text: str) -> str:
    """A page's first heading, without the #s ("" when it has none)."""
    return next((x.lstrip("#").strip() for x in text.splitlines() if x.startswith("#")), "")


def other_pages() -> list[str]:
    """The pages in results/ that RESULTS.md does not inline, in name order."""
    return sorted(p.stem for p in RESULTS.glob("*.md") if p.stem not in INLINED)


def render() -> str:
    """The text of RESULTS.md, from the pages in results/ (reads only)."""
    texts = {name: (RESULTS / f"{name}.md").read_text().strip() for name in INLINED}
    parts = [HEAD, targets_table(texts)]
    parts += [as_section(text) for text in texts.values()]
    links = []
    for name in other_pages():
        head = title((RESULTS / f"{name}.md").read_text())
        links.append(f"- [{name}.md](results/{name}.md)" + (f": {head}" if head else ""))
    parts.append("## Other result pages\n\nNot inlined above: notes and side studies. This file "
                 "is generated: edit a page in `results/`, then run "
                 "`python -m benchmarks.run --collect`.\n\n" + "\n".join(links) + "\n")
    return "\n".join(parts)


def collect() -> Path:
    """Write :func:`render`'s text to RESULTS.md (atomically)."""
    out = HERE / "RESULTS.md"
    text = render()
    with atomic_path(out) as tmp:
        tmp.write_text(text)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", action="append", choices=sorted(SCRIPTS))
    parser.add_argument("--skip", action="append", default=[], choices=sorted(SCRIPTS))
    parser.add_argument("--speed", action="store_true",
                        help=f"the speed benchmarks only: {', '.join(SPEED)}")
    parser.add_argument("--collect", action="store_true")
    args = parser.parse_args()
    if not args.collect:
        only = args.only or (SPEED if args.speed else list(SCRIPTS))
        for name in [n for n in only if n not in args.skip]:
            print(f"== {name} {time.strftime('%H:%M:%S')}", flush=True)
            subprocess.run([sys.executable, str(HERE / SCRIPTS[name]), *ARGS.get(name, [])],
                           check=True, cwd=HERE.parent)
    print(f"wrote {collect()}")


if __name__ == "__main__":
    main()

#!/usr/bin/env bash
# Install LeRobot 0.4.4's DiffusionPolicy for benchmarks/bench_peers.py, leaving torch alone.
#
#   bash benchmarks/install_lerobot.sh [DIR]      # default DIR: .peers/lerobot in the repository
#
# lerobot 0.4.4 declares torch<2.11, huggingface-hub<0.36 and diffusers<0.36; letting pip resolve
# that would replace our torch 2.13 (CPU) with a CUDA build. So every package of the
# benchmarks/lerobot-pins.txt (lerobot and the few modules its diffusion policy imports, each
# pinned) is installed with --no-deps into DIR, a folder of its own, and DIR is registered with
# one .pth file in the environment's site-packages: Python's `site` appends a .pth entry after
# site-packages itself, so whatever the environment already has (torch, numpy, diffusers,
# huggingface-hub, ...) wins over DIR's copies (what it lacks, e.g. pandas, becomes importable
# from DIR). Remove that .pth file (printed below) to undo.
# PyPI's torchvision 0.28 is a CUDA build whose compiled ops cannot load against the CPU torch;
# bench_peers.py imports its Python part anyway (see `import_lerobot` there).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DIR="${1:-$ROOT/.peers/lerobot}"
PY="${PYTHON:-python}"

torch_before="$("$PY" -c 'import torch; print(torch.__version__)')"
mapfile -t PKGS < <(sed -e 's/#.*//' -e '/^[[:space:]]*$/d' -e 's/[[:space:]]*$//' "$ROOT/benchmarks/lerobot-pins.txt")
echo "installing ${#PKGS[@]} packages with --no-deps into $DIR: ${PKGS[*]}"
"$PY" -m pip install --no-deps --upgrade --target "$DIR" "${PKGS[@]}"

torch_after="$("$PY" -c 'import torch; print(torch.__version__)')"
if [[ "$torch_before" != "$torch_after" ]]; then
    echo "error: torch changed from $torch_before to $torch_after" >&2
    exit 1
fi
if [[ -e "$DIR/torch" ]]; then
    echo "error: a torch was installed into $DIR; remove that folder" >&2
    exit 1
fi
echo "torch unchanged: $torch_after"
PTH="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/torchrl_hdp_peers_lerobot.pth"
echo "$(cd "$DIR" && pwd)" > "$PTH"
echo "registered $DIR in $PTH"
cd "$ROOT"
"$PY" benchmarks/bench_peers.py --check-lerobot

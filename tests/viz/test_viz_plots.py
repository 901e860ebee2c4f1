"""PNG plots: training curves from a run's CSVs, and a grid of real Push-T rollouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("pymunk")

from PIL import Image  # noqa: E402
from viz_helpers import N_STEPS, SEEDS, tiny_rollout  # noqa: E402

from torchrl_hdp.viz import plot_rollout_grid, plot_training_curves  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(path) -> tuple[int, int]:
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG"
        return im.size


def test_training_curves_png(tmp_path):
    scalars = tmp_path / "logs" / "hdp" / "scalars"
    (scalars / "eval").mkdir(parents=True)
    steps = np.arange(0, 400, 2)
    (scalars / "loss_actor.csv").write_text(
        "".join(f"{s},{math.exp(-s / 40) + 1e-3}\n" for s in steps))
    (scalars / "q_mean.csv").write_text("".join(f"{s},{-1 + s / 400}\n" for s in steps))
    (scalars / "eval" / "score.csv").write_text("100,0.2\n200,0.4\n300,0.5\n")
    out = tmp_path / "plots" / "training_curves.png"
    fig = plot_training_curves(tmp_path, out, ncols=2, panel_size=(4.0, 3.0), dpi=50)
    assert _png_size(out) == (400, 300)  # 2 x 2 panels of 4 x 3 in at 50 dpi
    assert [p.name for p in out.parent.iterdir()] == ["training_curves.png"]
    titles = {ax.get_title(): ax for ax in fig.axes}
    assert set(titles) == {"eval/score", "loss_actor", "q_mean"}
    assert titles["loss_actor"].get_yscale() == "log"  # spans decades
    assert titles["q_mean"].get_yscale() == "linear"  # crosses zero
    assert titles["eval/score"].get_yscale() == "linear"


def test_training_curves_without_csv_raises(tmp_path):
    with pytest.raises(FileNotFoundError):
        plot_training_curves(tmp_path, tmp_path / "c.png")
    assert not (tmp_path / "c.png").exists()


@pytest.mark.parametrize("n, ncols, panels, size", [(2, None, 2, (300, 150)),
                                                    (3, 2, 3, (300, 300)),
                                                    (10, None, 3, (450, 150))])
def test_rollout_grid_png(tmp_path, n, ncols, panels, size):
    td = tiny_rollout()
    out = tmp_path / f"grid_{n}.png"
    fig = plot_rollout_grid(td, out, n=n, ncols=ncols, seeds=list(SEEDS), panel_size=3.0,
                            dpi=50)
    assert len(fig.axes) == panels
    assert _png_size(out) == size
    for i, ax in enumerate(fig.axes):
        score = float(td[i]["next", "reward"].max())
        assert ax.get_title() == f"episode {SEEDS[i]} · score {score:.2f} · {N_STEPS} steps"
        assert ax.get_ylim() == (512.0, 0.0)  # y down, as the env renders
        # goal (2 pieces) + block start (2) + block end (2) + agent start/end circles
        assert len(ax.patches) == 8
        # the objective contact of each of the 3 plans is marked
        assert sum(len(c.get_offsets()) for c in ax.collections) == 3


def test_rollout_grid_takes_a_list_of_episodes(tmp_path):
    td = tiny_rollout()
    fig = plot_rollout_grid([td[0], td[1:]], tmp_path / "g.png", n=4)
    assert len(fig.axes) == 3

"""The Tilt learning-curve plot reads the kept runs and counts HDP's steps as Actor steps."""

from pathlib import Path

from benchmarks import plot_tilt_curve

KEPT = Path(__file__).resolve().parents[1] / "benchmarks/results/tilt_runs"


def test_hdp_steps_exclude_the_guider_and_critic_phase():
    # HDP's log counts the 3 000 Guider + Critic steps first: evaluations logged at 8 000 ..
    # 23 000 are the Actor's 5 000 .. 20 000, where Diffusion Policy's log already is
    label, steps, rows = plot_tilt_curve.curve(KEPT / "cpu_long_hdp_seed0")
    assert label == "HDP" and steps == [5000, 10000, 15000, 20000]
    assert [r["step"] for r in rows] == [8000, 13000, 18000, 23000]
    label, steps, _ = plot_tilt_curve.curve(KEPT / "cpu_long_dp_seed0")
    assert label == "Diffusion Policy" and steps == [5000, 10000, 15000, 20000]


def test_the_plot_is_written(tmp_path):
    out = plot_tilt_curve.main(["--out", str(tmp_path / "curve.png")])
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"

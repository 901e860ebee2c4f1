"""bench_prompts_movet's pieces: the paired comparison and the results page (by hand)."""

import argparse
import json

import pytest

from benchmarks import bench_prompts_movet as bench


def _seed(seed, iou, s1, s2, fell=False):
    return {"seed": seed, "final_iou": iou, "final_stage1_success": s1, "final_success": s2,
            "fell": fell}


def _row(policy, per, preset="cpu", **extra):
    return {"policy": policy, "run": "outputs/r", "preset": preset, "train_steps": 9,
            "per_seed": per, "final_iou": sum(r["final_iou"] for r in per) / len(per),
            "stage1_rate": sum(r["final_stage1_success"] for r in per) / len(per),
            "stage2_rate": sum(r["final_success"] for r in per) / len(per),
            "fall_rate": sum(r["fell"] for r in per) / len(per), **extra}


def _args(tmp_path):
    return argparse.Namespace(raw=str(tmp_path / "raw"), page=str(tmp_path / "page.md"))


def test_paired_differences_by_hand():
    a = [_seed(0, 0.9, True, True), _seed(1, 0.2, False, False), _seed(2, 0.5, True, False)]
    b = [_seed(0, 0.6, True, False), _seed(1, 0.2, False, False), _seed(2, 0.8, True, True)]
    d = bench.paired(a, b)
    # differences 0.3, 0, -0.3: mean 0, sample sd 0.3, se 0.3 / sqrt(3)
    assert d["iou"] == pytest.approx(0.0, abs=1e-12)
    assert d["iou_se"] == pytest.approx(0.3 / 3 ** 0.5)
    assert (d["gained"], d["lost"]) == (1, 1)
    with pytest.raises(ValueError, match="different seeds"):
        bench.paired(a[:2], b[1:])


def test_the_page_says_not_measured_until_real_runs_exist(tmp_path):
    args = _args(tmp_path)
    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / "HDP.json").write_text(json.dumps(
        _row("HDP", [_seed(0, 0.1, False, False)], preset="smoke")))
    md = bench.report(args).read_text()
    assert "Not measured yet" in md and bench.COMMAND in md and "pipeline check" in md
    assert "| HDP |" not in md


def test_the_page_pairs_prompts_with_hdp(tmp_path):
    args = _args(tmp_path)
    raw = tmp_path / "raw"
    raw.mkdir()
    hdp = [_seed(0, 0.5, False, False), _seed(1, 0.9, True, True)]
    sup = [_seed(0, 0.9, True, True), _seed(1, 0.9, True, True)]
    dp = [_seed(0, 0.1, False, False, fell=True), _seed(1, 0.3, False, False)]
    events = [[0, 5, "edge", [0.0] * 8], [0, 9, "touched", None], [0, 30, "oscillation",
              [0.0] * 8], [0, 70, "timeout", None]]
    for name, per, extra in (("Diffusion Policy", dp, {}), ("HDP", hdp, {}),
                             ("HDP w/ prompts", sup, {"prompts_per_episode": [2, 0],
                                                      "prompt_reasons": [{"edge": 1,
                                                                          "oscillation": 1}, {}],
                                                      "events": events})):
        (raw / f"{name.replace(' ', '_').replace('/', '')}.json").write_text(
            json.dumps(_row(name, per, **extra)))
    md = bench.report(args).read_text()
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")][1:]
    assert [ln.split(" | ")[0] for ln in lines] == ["| Diffusion Policy", "| HDP",
                                                    "| HDP w/ prompts"]
    assert lines[0].startswith("| Diffusion Policy | 0.00 | 0.00 | 0.200 | 0.50 | – |")
    # paired: IoU +0.4 on seed 0, 0 on seed 1 -> +0.2 ± 0.2; one stage-2 success gained
    assert "| HDP w/ prompts | 1.00 | 1.00 | 0.900 | 0.00 | +0.200 ± 0.200; +1 / −0 | " in md
    assert "1.00, 2 (edge 0.50, oscillation 0.50) | timeout 1, touched 1 | 0.71, 0.74 |" in md


def test_prompt_ends_count_only_the_scored_episodes(tmp_path):
    """Events include the prompts of episodes auto-reset after a fall (unscored); the ends
    column counts the scored episodes' (``prompt_ends``), like prompts / episode."""
    args = _args(tmp_path)
    raw = tmp_path / "raw"
    raw.mkdir()
    per = [_seed(0, 0.5, False, False), _seed(1, 0.9, True, True)]
    events = [[0, 5, "edge", [0.0] * 8], [0, 9, "touched", None],  # seed 0's episode
              [0, 4, "oscillation", [0.0] * 8], [0, 60, "timeout", None]]  # after its reset
    for name, extra in (("HDP", {}), ("HDP w/ prompts", {
            "prompts_per_episode": [1, 0], "prompt_reasons": [{"edge": 1}, {}],
            "prompt_ends": [{"touched": 1}, {}], "events": events})):
        (raw / f"{name.replace(' ', '_').replace('/', '')}.json").write_text(
            json.dumps(_row(name, per, **extra)))
    md = bench.report(args).read_text()
    assert "0.50, 1 (edge 0.50) | touched 1 |" in md and "timeout" not in md.split("\n| HDP w/")[1]

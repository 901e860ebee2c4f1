import json

import pytest

from benchmarks import paired_eval


def _run(path, scores, periodic=()):
    path.mkdir()
    ev = {"per_seed": [{"seed": 100000 + i, "score": s} for i, s in enumerate(scores)],
          "periodic": [{"step": 100 * (i + 1), "score": s} for i, s in enumerate(periodic)]}
    (path / "eval.json").write_text(json.dumps(ev))
    return str(path)


def test_paired_against_two_kept_runs_by_hand(tmp_path):
    new = _run(tmp_path / "new", [1.0, 0.5, 0.0, 0.5], periodic=[0.2, 0.6, 0.4])
    a = _run(tmp_path / "a", [0.5, 0.5, 0.5, 0.5])
    b = _run(tmp_path / "b", [1.0, 0.5, 0.0, 0.1])
    lines = paired_eval.main([new, a, b]).splitlines()
    assert lines[2].endswith("| 0.500 | 0.600 / 0.400 |")  # max 0.6, mean of (0.2, 0.6, 0.4)
    assert lines[3].endswith("| 0.500 | – |")  # no periodic evaluations
    # new - a: 0.5, 0, -0.5, 0: mean 0, sd sqrt(1/6) = 0.408, s.e. 0.204; 1 win 2 ties 1 loss
    assert "new − " in lines[6] and "+0.000 ± 0.204" in lines[6] and "(1 / 2 / 1," in lines[6]
    # new - b: 0, 0, 0, 0.4: one win, three ties
    assert "+0.100 ± 0.100" in lines[7] and "(1 / 3 / 0," in lines[7]
    assert "pooled" in lines[8] and "(8 pairs)" in lines[8]


def test_other_test_seeds_are_refused(tmp_path):
    new = _run(tmp_path / "new", [1.0, 0.5])
    other = tmp_path / "other"
    other.mkdir()
    (other / "eval.json").write_text(json.dumps({"per_seed": [{"seed": 7, "score": 1.0},
                                                               {"seed": 8, "score": 0.0}]}))
    with pytest.raises(SystemExit, match="other test seeds"):
        paired_eval.main([new, str(other)])
    with pytest.raises(SystemExit, match="per_seed has no 'iou'"):
        paired_eval.main([new, new, "--key", "iou"])

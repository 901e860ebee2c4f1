import json

from benchmarks import report_movet


def _run(root, name, ious, lengths, stage1, train_s=600.0):
    d = root / name
    d.mkdir()
    seeds = [{"seed": 100000 + i, "final_iou": v, "length": n, "final_stage1_success": s,
              "final_success": False} for i, (v, n, s) in enumerate(zip(ious, lengths, stage1))]
    ev = {"task": "movet", "demos": 128, "final_iou": sum(ious) / len(ious),
          "train_seconds": train_s, "per_seed": seeds}
    (d / "eval.json").write_text(json.dumps(ev))


def test_rows_and_the_paired_difference_by_hand(tmp_path):
    _run(tmp_path, "cpu_push_hdp_seed0", [0.9, 0.2, 0.1, 0.4], [800, 300, 800, 800],
         [True, False, False, False], train_s=1800)
    _run(tmp_path, "cpu_push_dp_seed0", [0.5, 0.2, 0.3, 0.0], [800, 800, 800, 120],
         [False, False, False, False])
    (tmp_path / "not_a_run").mkdir()  # ignored: the name does not parse
    md = report_movet.main([str(tmp_path)])
    lines = md.splitlines()
    assert lines[2] == ("| cpu_push_hdp_seed0 | HDP | push (128 demos) | 0.400 | 1 / 4 | 0 / 4 | "
                        "0.90 | 1 | 30 |")
    assert lines[3].startswith("| cpu_push_dp_seed0 | Diffusion Policy |")
    assert len(lines) == 6  # header, rule, 2 rows, blank, one paired line
    # differences 0.4, 0, -0.2, 0.4: mean 0.15, sd 0.3, s.e. 0.3 / 2 = 0.15; 2 wins 1 tie 1 loss
    assert "+0.150 ± 0.150 final IoU (2 / 1 / 1," in lines[5]

"""benchmarks/common.py's table formatting of paired comparisons, against hand-written rows."""

from benchmarks.common import md_row, paired_cells, paired_diff
from torchrl_hdp.eval.stats import paired_comparison


def _comparison():
    # run 1: diffs +0.5, 0, +0.25; run 2: -0.25, +0.25 (all exact in binary) -> 5 pairs
    return paired_comparison([[1.0, 0.5, 0.25], [0.25, 0.75]], [[0.5, 0.5, 0.0], [0.5, 0.5]])


def test_a_paired_difference_reads_mean_plus_minus_its_standard_error():
    c = _comparison()
    # by hand: mean 0.75 / 5 = 0.15; squared deviations sum to 0.325, s.d. sqrt(0.325 / 4) =
    # 0.2850, s.e. 0.2850 / sqrt(5) = 0.1275; sign test, 3 wins to 1 loss: 2 * 5 / 16 = 0.625
    assert paired_diff(c) == "+0.150 ± 0.127"
    assert paired_diff(c, p=True) == "+0.150 ± 0.127, 0.625"


def test_the_cells_of_one_comparison_in_table_order():
    c = _comparison()
    # A: mean of the run means (0.5833, 0.5) = 0.5417; B: (0.3333, 0.5) = 0.4167
    assert md_row("arm", c["n"], *paired_cells(c)) == (
        "| arm | 5 | 0.542 | 0.417 | +0.150 ± 0.127 | 3 / 1 / 1 | 0.625 |\n")
    assert paired_cells(c, means="ba", per_run=True) == [
        "0.417", "0.542", "+0.150 ± 0.127", "+0.250, +0.000", "3 / 1 / 1", "0.625"]
    assert paired_cells(c, means="", record=False) == ["+0.150 ± 0.127", "0.625"]

"""The contact re-ranker of benchmarks/bench_rerank.py, on a problem built by hand."""

import torch

from benchmarks.bench_rerank import ContactScore, flagged_scores, train_score


def _problem(n: int, seed: int) -> dict:
    # the "demonstrator" touches where the agent is (obs dims 18-19 of the last frame); of 4
    # flagged draws one lies within 0.05 of it, the others anywhere in [-1, 1]^2
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, 2, 20, generator=g) * 2 - 1
    label = torch.cat([obs[:, -1, 18:20], torch.ones(n, 1)], -1)
    draws = torch.cat([torch.rand(n, 4, 2, generator=g) * 2 - 1, torch.ones(n, 4, 1)], -1)
    good = torch.randint(0, 4, (n,), generator=g)
    draws[torch.arange(n), good, :2] = label[:, :2] + 0.05 * (torch.rand(n, 2, generator=g) - 0.5)
    return {"obs": obs, "label": label, "draws": draws, "good": good}


def test_the_score_learns_to_pick_the_draw_where_the_demonstrator_would_touch():
    score = train_score(_problem(1024, 0), steps=500, batch=128)
    test = _problem(512, 1)
    with torch.no_grad():
        pick = flagged_scores(score, test["obs"], test["draws"]).argmax(-1)
    # chance is 1 / 4; a score that reads the agent's position from the window finds it
    assert (pick == test["good"]).float().mean() > 0.8


def test_unflagged_candidates_are_never_picked_when_a_flagged_one_exists():
    score = ContactScore(40, 3)
    draws = torch.zeros(3, 5, 3)
    draws[:, 2, 2] = 1.0  # only candidate 2 is flagged
    pick = flagged_scores(score, torch.randn(3, 2, 20), draws).argmax(-1)
    assert pick.tolist() == [2, 2, 2]

"""TorchRL's loss contract, ported to the four HDP losses.

The checks follow pytorch/rl ``test/objectives/`` (``LossModuleTestBase``, the TD3 tests,
``test_loss_module.py``, ``test_diffusion_bc.py``): tensordict keys and ``set_keys`` inside a
forward, the no-tensordict call, reductions, ``state_dict``, ``deepcopy``, dtype casts,
gradient isolation, ``SoftUpdate``/``HardUpdate``, vmap randomness, the value estimator and
truncation. Expectations are computed independently (by hand or by calling the networks head
by head), never from the loss's own output.
"""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
import torch
from hdp_loss_helpers import (
    ACT,
    CON,
    OBS,
    T_O,
    T_P,
    T_R,
    B,
    make_actor,
    make_batch,
    make_critic,
    make_guider,
)
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.objectives import HardUpdate, SoftUpdate, ValueEstimators

from torchrl_hdp.objectives import GuiderLoss, HDPActorLoss, HDPCriticLoss, HDPLoss

KINDS = ("guider", "critic", "actor", "hdp")


def build(kind: str, critic=None, **kw):
    """One loss of each kind, seeded; the critic losses get a SoftUpdate (as in training)."""
    torch.manual_seed(0)
    if kind == "guider":
        return GuiderLoss(make_guider(), **kw)
    if kind == "critic":
        loss = HDPCriticLoss(critic or make_critic(), **kw)
        SoftUpdate(loss, tau=0.005)
        return loss
    if kind == "actor":
        critic_loss = HDPCriticLoss(critic or make_critic())
        SoftUpdate(critic_loss, tau=0.005)
        return HDPActorLoss(make_actor(), critic_loss, eta=0.5, **kw)
    return HDPLoss(make_guider(), make_actor(), critic or make_critic(), eta=0.5, **kw)


def full_batch(batch: int = B, seed: int = 0) -> TensorDict:
    """make_batch plus what ActionNoise and an env add: the critic's noised copy, TorchRL's
    terminated / truncated / done."""
    td = make_batch(batch, seed)
    g = torch.Generator().manual_seed(seed + 100)
    noisy = (td["noise_level"] > 0).view(-1, 1, 1)
    td["noised_action"] = td["action"] + noisy * 0.1 * torch.randn(td["action"].shape, generator=g)
    flags = torch.zeros(batch, 1, dtype=torch.bool)
    td["next", "terminated"] = flags.clone()
    td["next", "truncated"] = flags.clone()
    td["next", "done"] = flags.clone()
    return td


def seeded(loss, td, seed: int = 1, **kw):
    torch.manual_seed(seed)
    return loss(td, **kw)


def loss_keys(out) -> list[str]:
    return [k for k in out.keys() if k.startswith("loss_")]


# keys each loss reads, renamed (root and "next" level)
RENAME = {
    "observation": "obs",
    "objective_contact": "oc",
    "action": "act",
    "reward": "rew",
    "reached": "reach",
    "terminated": "term",
    "noise_level": "nl",
    "noised_action": "nact",
}


def renamed(td: TensorDict) -> TensorDict:
    out = td.clone()
    for sub in (out, out["next"]):
        for old, new in RENAME.items():
            if old in sub.keys():
                sub.rename_key_(old, new)
    return out


# ------------------------------------------------------------------------- keys
@pytest.mark.parametrize("kind", KINDS)
def test_set_keys_in_a_forward(kind):
    td = full_batch()
    ref = build(kind)
    loss = build(kind)
    accepted = set()
    for part in loss._parts() if kind == "hdp" else [loss]:
        accepted |= set(part._AcceptedKeys.__dataclass_fields__)
    loss.set_keys(**{k: v for k, v in RENAME.items() if k in accepted})
    if kind in ("critic", "hdp"):
        loss.set_keys(priority="prio")
    for old, new in RENAME.items():
        if old in accepted:
            assert old not in loss.in_keys and ("next", old) not in loss.in_keys
            assert new in loss.in_keys or ("next", new) in loss.in_keys
    td_new = renamed(td)
    out_ref, out = seeded(ref, td), seeded(loss, td_new)
    assert set(out.keys()) == set(out_ref.keys())
    for key in out_ref.keys():
        torch.testing.assert_close(out[key], out_ref[key])
    if kind in ("critic", "hdp"):  # the per-sample priority goes where it was told to
        torch.testing.assert_close(td_new["prio"], td["td_error"])
    with pytest.raises(ValueError):
        loss.set_keys(not_a_key="x")


@pytest.mark.parametrize("kind", KINDS)
def test_no_tensordict_call(kind):
    td = full_batch()
    loss = build(kind)
    ref = seeded(loss, td)
    kwargs = {
        "_".join(k) if isinstance(k, tuple) else k: td.get(k)
        for k in loss.in_keys
        if k in td.keys(True)
    }
    torch.manual_seed(1)
    vals = loss(**kwargs)
    vals = vals if isinstance(vals, tuple) else (vals,)
    assert len(vals) == len(loss.out_keys)
    for key, val in zip(loss.out_keys, vals):
        torch.testing.assert_close(val, ref[key])


@pytest.mark.parametrize("kind", KINDS)
def test_select_out_keys(kind):
    td = full_batch()
    loss = build(kind)
    first = loss.out_keys[0]
    ref = seeded(loss, td)
    loss.select_out_keys(first)
    assert loss.out_keys == [first]
    out = seeded(loss, td)
    assert list(out.keys()) == [first]
    torch.testing.assert_close(out[first], ref[first])
    kwargs = {
        "_".join(k) if isinstance(k, tuple) else k: td.get(k)
        for k in loss.in_keys
        if k in td.keys(True)
    }
    torch.manual_seed(1)
    torch.testing.assert_close(loss(**kwargs), ref[first])  # one output: a tensor
    with pytest.raises(ValueError):
        loss.select_out_keys("loss_unknown")
    loss.reset_out_keys()
    assert set(seeded(loss, td).keys()) == set(ref.keys())


def test_hdp_select_out_keys_and_parts_skip_the_other_parts():
    td = full_batch()
    loss = build("hdp")
    calls = {name: 0 for name in ("guider", "critic", "actor")}
    for name, net in (
        ("guider", loss.guider_loss.guider_network),
        ("critic", loss.critic_loss.qvalue_network),
        ("actor", loss.actor_loss.actor_network),
    ):
        sub = net.encoder if hasattr(net, "encoder") else net
        sub.register_forward_hook(lambda *a, n=name: calls.__setitem__(n, calls[n] + 1))
    loss.select_out_keys("loss_qvalue")
    loss(td)
    assert calls["guider"] == 0 and calls["critic"] > 0
    loss.reset_out_keys()
    for key in calls:
        calls[key] = 0
    out = loss(td, parts=("guider",))
    assert list(out.keys()) == ["loss_guider"] and calls["critic"] == 0
    with pytest.raises(ValueError, match="unknown parts"):
        loss(td, parts=("critics",))


# -------------------------------------------------------------------- reduction
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
def test_reduction(kind, reduction):
    td = full_batch()
    per = seeded(build(kind, reduction="none"), td)
    out = seeded(build(kind, reduction=reduction), td)
    for key in loss_keys(per):
        p = per[key]
        assert p.shape == (B,), key
        expected = {"mean": p.mean(), "sum": p.sum(), "none": p}[reduction]
        torch.testing.assert_close(out[key], expected)


# ----------------------------------------------------------- state, copies, dtype
@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_round_trip(kind):
    td = full_batch()
    a = build(kind)
    b = copy.deepcopy(a)
    with torch.no_grad():  # other weights everywhere
        for p in b.parameters():
            p.add_(1.0)
    b.load_state_dict(a.state_dict())
    ra, rb = seeded(a, td), seeded(b, td)
    for key in ra.keys():
        torch.testing.assert_close(ra[key], rb[key])


def test_hdp_state_dict_holds_every_tensor_once():
    loss = build("hdp")
    sd = loss.state_dict()
    assert not any(k.startswith(("actor_loss.critic_loss.", "target_qvalue")) for k in sd)
    assert any(k.startswith("critic_loss.target_qvalue_network_params.") for k in sd)
    ptrs = [v.data_ptr() for v in sd.values() if v.numel()]
    assert len(ptrs) == len(set(ptrs))
    # the layout of the checkpoints written before the actor loss held its critic: loads
    fresh = build("hdp")
    with torch.no_grad():
        for p in fresh.parameters():
            p.zero_()
    fresh.load_state_dict(sd)  # strict
    for k, v in fresh.state_dict().items():
        torch.testing.assert_close(v, sd[k])
    assert fresh.actor_loss.critic_loss is fresh.critic_loss
    # parameters are listed once each (optimisers), the actor loss lists only the actor's
    ids = [id(p) for p in loss.parameters()]
    assert len(ids) == len(set(ids))
    actor_ids = {id(p) for p in loss.actor_loss.parameters()}
    assert actor_ids == {
        id(p)
        for p in loss.actor_loss.actor_network_params.values(True, True)
        if isinstance(p, torch.nn.Parameter)
    }


@pytest.mark.parametrize("kind", KINDS)
def test_deepcopy(kind):
    td = full_batch()
    loss = build(kind)
    twin = copy.deepcopy(loss)
    ra, rb = seeded(loss, td), seeded(twin, td)
    for key in ra.keys():
        torch.testing.assert_close(ra[key], rb[key])
    mine = {p.data_ptr() for p in loss.parameters()}
    assert not mine & {p.data_ptr() for p in twin.parameters()}
    if kind in ("actor", "hdp"):  # the copy holds its own critic, the one it trains
        actor = twin if kind == "actor" else twin.actor_loss
        original = loss if kind == "actor" else loss.actor_loss
        critic = actor.critic_loss
        assert critic is not original.critic_loss
        if kind == "hdp":
            assert critic is twin.critic_loss
        q_before = seeded(original, td)["q_actor"]
        torch.testing.assert_close(seeded(actor, td)["q_actor"], q_before)
        with torch.no_grad():
            for p in critic.qvalue_network_params.values(True, True):
                p.add_(0.5)
        assert seeded(actor, td)["q_actor"] != q_before
        assert seeded(original, td)["q_actor"] == q_before


@pytest.mark.parametrize("kind", KINDS)
def test_dtype_cast(kind):
    td = full_batch()
    loss = build(kind)
    seeded(loss, td)  # a forward before the cast must not pin anything to float32
    loss.to(torch.float64)
    td64 = td.apply(lambda t: t.double() if t.is_floating_point() else t)
    out = seeded(loss, td64)
    for key in loss_keys(out):
        assert out[key].dtype == torch.float64 and out[key].isfinite(), key
    sum(out[k] for k in loss_keys(out)).backward()


# ------------------------------------------------------------ gradient isolation
def test_gradient_isolation_per_loss_entry():
    """Each loss_* entry reaches only its own network; targets never get a gradient."""
    td = full_batch()
    loss = build("hdp")
    owner = {
        "loss_guider": "guider_loss.",
        "loss_qvalue": "critic_loss.",
        "loss_actor_bc": "actor_loss.",
        "loss_actor_q": "actor_loss.",
    }
    for key, prefix in owner.items():
        loss.zero_grad(set_to_none=True)
        seeded(loss, td.clone())[key].backward()
        reached = {
            n for n, p in loss.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0
        }
        assert reached and all(n.startswith(prefix) for n in reached), (key, reached)
        for t in loss.critic_loss.target_qvalue_network_params.values(True, True):
            assert t.grad is None and not t.requires_grad


@pytest.mark.parametrize("kind", KINDS)
def test_bad_entries_are_named(kind):
    """A contact of the wrong width, and a NaN in any floating input entry, raise a ValueError
    that names the key; ``check_inputs=False`` skips the checks."""
    loss = build(kind)
    td = full_batch()
    bad = td.clone()
    bad["objective_contact"] = torch.zeros(B, CON + 1)
    with pytest.raises(ValueError, match="objective_contact"):
        loss(bad)
    floating = [k for k in loss.in_keys if k in td.keys(True) and td[k].is_floating_point()]
    assert {"observation", "action"} & set(floating)
    for key in floating:
        bad = td.clone()
        bad[key].view(-1)[0] = float("nan")
        with pytest.raises(ValueError, match=re.escape(repr(key))):
            loss(bad)
    build(kind, check_inputs=False)(bad)  # skipped on request


@pytest.mark.parametrize("kind", KINDS)
def test_input_entries_not_modified(kind):
    td = full_batch()
    before = td.clone()
    seeded(build(kind), td)
    assert (td.exclude("td_error") == before).all()  # TorchRL's losses add only the priority


# ------------------------------------------------------------------- updaters
@pytest.mark.parametrize("kind", ["critic", "hdp"])
@pytest.mark.parametrize("updater", ["soft", "hard"])
def test_target_updaters(kind, updater):
    loss = build(kind)
    critic = loss if kind == "critic" else loss.critic_loss
    up = (
        SoftUpdate(loss, tau=0.1)
        if updater == "soft"
        else HardUpdate(loss, value_network_update_interval=1)
    )
    with torch.no_grad():
        for p in critic.qvalue_network_params.values(True, True):
            p.add_(1.0)
    src = critic.qvalue_network_params.detach().clone()
    tgt = critic.target_qvalue_network_params.clone()
    up.step()
    if updater == "soft":  # θ' ← θ' + τ (θ − θ')
        expected = tgt.apply(lambda t, s: t + 0.1 * (s - t), src)
    else:  # TorchRL's HardUpdate counts 0, 1, ... and copies when the count reaches 1
        torch.testing.assert_close(critic.target_qvalue_network_params.to_dict(), tgt.to_dict())
        up.step()
        expected = src
    torch.testing.assert_close(critic.target_qvalue_network_params.to_dict(), expected.to_dict())


@pytest.mark.parametrize("kind", ["guider", "actor"])
def test_updaters_refuse_losses_without_targets(kind):
    with pytest.raises(RuntimeError, match="Did not find any target"):
        SoftUpdate(build(kind), tau=0.1)


# ------------------------------------------------------------- vmap randomness
def _dropout_critic():
    critic = make_critic()
    critic.q_net.insert(1, torch.nn.Dropout(0.5))
    return critic


@pytest.mark.parametrize("kind", ["critic", "actor", "hdp"])
def test_vmap_randomness(kind):
    """A random layer in the vmapped critic heads: 'different' draws per head, 'same' shares
    the draw, 'error' raises (set on the loss, reaching the critic it holds)."""
    td = full_batch()
    loss = build(kind, critic=_dropout_critic())
    critic = {
        "critic": loss,
        "actor": getattr(loss, "critic_loss", None),
        "hdp": getattr(loss, "critic_loss", None),
    }[kind]
    net = critic.qvalue_network
    inputs = critic.network_input(td)
    params = critic.qvalue_network_params
    # identical heads: only the randomness mode can make their outputs differ
    with torch.no_grad():
        params.apply(lambda p: p.copy_(p[:1].expand_as(p)))
    for mode in ("different", "same"):
        loss.set_vmap_randomness(mode)
        assert critic.vmap_randomness == mode
        q = critic.qvalues(inputs, params)
        assert q.shape == (2, B)
        assert torch.equal(q[0], q[1]) == (mode == "same"), mode
        assert all(v.isfinite() for v in seeded(loss, td).values())
    loss.set_vmap_randomness("error")
    with pytest.raises(RuntimeError, match="random"):
        critic.qvalues(inputs, params)
    with pytest.raises(ValueError):
        loss.set_vmap_randomness("sometimes")
    del net


def test_vmap_randomness_on_the_guider_is_accepted():
    td = full_batch()
    loss = build("guider")
    ref = seeded(loss, td)
    loss.set_vmap_randomness("different")
    assert loss.vmap_randomness == "different"
    torch.testing.assert_close(seeded(loss, td)["loss_guider"], ref["loss_guider"])


# ---------------------------------------------------- value estimator, truncation
@torch.no_grad()
def _head_values(critic: HDPCriticLoss, td: TensorDict, params) -> torch.Tensor:
    """Q of every head of ``params`` on ``td``, (heads, B), calling the Critic module with each
    head in turn (not the loss's vmapped path)."""
    net = critic.qvalue_network
    heads = []
    for i in range(critic.num_qvalue_nets):
        with params[i].to_module(net):
            heads.append(net(td.clone())["state_action_value"].squeeze(-1))
    return torch.stack(heads)


def _min_target_q(critic: HDPCriticLoss, td: TensorDict) -> torch.Tensor:
    """min_i Q'_i(O', C', A') of the target heads."""
    nxt = td["next"].select("observation", "objective_contact", "action")
    return _head_values(critic, nxt, critic.target_qvalue_network_params).min(0).values


def _expected_q_and_target(critic: HDPCriticLoss, td: TensorDict):
    """Q_i(O, C, Ã) of the online heads on the noised copy (eq. 431) and the target
    y = r + 0.95 (1 − reached) min_i Q'_i (eq. 49), 0 on major noise (eq. 433)."""
    cur = td.select("observation", "objective_contact")
    cur["action"] = td["noised_action"]
    q = _head_values(critic, cur, critic.qvalue_network_params)
    reached = td["next", "reached"].squeeze(-1)
    y = td["next", "reward"].squeeze(-1) + 0.95 * _min_target_q(critic, td) * (~reached).float()
    return q, torch.where(td["noise_level"] == 2, torch.zeros_like(y), y)


def test_truncation_bootstraps_termination_and_reached_do_not():
    """TorchRL's convention: y = r + γ min Q' unless terminated (or, HDP's label, reached);
    truncated (done without terminated) bootstraps. One sample per call: target_value is y."""
    base = full_batch(1)
    base.exclude("noise_level", "noised_action", inplace=True)
    loss = build("critic")
    q_next = float(_min_target_q(loss, base))
    cases = {  # (reached, terminated, truncated, done) -> bootstraps
        (False, False, False, False): True,
        (False, False, True, True): True,
        (True, False, False, False): False,
        (False, True, False, True): False,
    }
    for (reached, terminated, truncated, done), boot in cases.items():
        td = base.clone()
        td["next", "reward"] = torch.tensor([[2.0]])
        for key, flag in (
            ("reached", reached),
            ("terminated", terminated),
            ("truncated", truncated),
            ("done", done),
        ):
            td["next", key] = torch.tensor([[flag]])
        expected = 2.0 + (0.95 * q_next if boot else 0.0)
        assert float(loss(td)["target_value"]) == pytest.approx(expected, rel=1e-6)


def test_value_estimator_and_schedulable_gamma():
    td = full_batch(4)
    td.exclude("noise_level", "noised_action", inplace=True)
    td["next", "reward"] = torch.tensor([[1.0], [0.0], [10.0], [0.0]])
    td["next", "reached"] = torch.tensor([[False], [False], [True], [False]])
    loss = build("critic")
    assert loss.value_type == ValueEstimators.TD0
    q_next = _min_target_q(loss, td).detach()
    r = td["next", "reward"].squeeze(-1)
    live = torch.tensor([1.0, 1.0, 0.0, 1.0])
    for gamma, how in ((0.5, "make"), (0.9, "assign")):
        buf = loss.gamma
        if how == "make":
            loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        else:
            loss.gamma = gamma
            assert loss.gamma is buf  # in place: a scheduler can hold the buffer
        assert float(loss.gamma) == pytest.approx(gamma)
        out = loss(td)
        torch.testing.assert_close(out["target_value"], (r + gamma * live * q_next).mean())
    with pytest.raises(NotImplementedError):
        loss.make_value_estimator(ValueEstimators.TDLambda)
    hdp = build("hdp")
    hdp.make_value_estimator(ValueEstimators.TD0, gamma=0.7)
    assert float(hdp.critic_loss.gamma) == pytest.approx(0.7)
    hdp.gamma = 0.6
    assert float(hdp.critic_loss.gamma) == pytest.approx(0.6)


def test_critic_scores_the_noised_copy_and_zeroes_major_targets():
    """eq. 431: Q(O, C, Ã) on the critic's noised copy; eq. 433: y = 0 on major noise."""
    td = full_batch(3)
    td["noise_level"] = torch.tensor([0, 1, 2])
    loss = build("critic", reduction="none")
    q, y = _expected_q_and_target(loss, td)
    assert y[2] == 0.0
    out = loss(td)
    torch.testing.assert_close(out["loss_qvalue"], ((q - y) ** 2).sum(0))
    torch.testing.assert_close(td["td_error"], (q - y).abs().max(0).values)


# ------------------------------------------------------------ prioritized replay
class _ArrayTree:
    """A numpy stand-in for torchrl's C++ segment trees (``torchrl._torchrl``), whose binary
    in this venv does not load against torch 2.13 (undefined symbol); TorchRL's own
    PrioritizedSampler code runs on top of it, with the same interface."""

    def __init__(self, size: int, kind: str) -> None:
        self.kind = kind
        self.v = np.full(size, np.inf if kind == "min" else 0.0)

    def __getitem__(self, i):
        return self.v[np.asarray(i)]

    def __setitem__(self, i, value) -> None:
        self.v[np.asarray(i)] = np.asarray(value)

    def query(self, left: int, right: int) -> float:
        part = self.v[int(left) : int(right)]
        return float(part.min() if self.kind == "min" else part.sum())

    def scan_lower_bound(self, mass):
        """The highest i with sum(v[:i]) <= mass."""
        return np.searchsorted(np.cumsum(self.v), np.asarray(mass), side="right")


@pytest.fixture
def segment_trees(monkeypatch):
    from torchrl.data.replay_buffers.samplers import prioritized

    if prioritized.SumSegmentTreeFp32 is None:
        for bits in ("32", "64"):
            monkeypatch.setattr(
                prioritized, f"SumSegmentTreeFp{bits}", lambda n: _ArrayTree(n, "sum")
            )
            monkeypatch.setattr(
                prioritized, f"MinSegmentTreeFp{bits}", lambda n: _ArrayTree(n, "min")
            )


def test_prioritized_buffer_updated_from_td_error(segment_trees):
    """TorchRL's PrioritizedSampler + rb.update_tensordict_priority on the critic's per-sample
    td_error: the stored priority is (|Q − y|_max + eps)^α, and sampling follows it."""
    n = 16
    data = full_batch(n, seed=3)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(n),
        sampler=PrioritizedSampler(n, alpha=1.0, beta=1.0, eps=1e-8),
        batch_size=n,
        priority_key="td_error",
    )
    rb.extend(data)
    loss = build("critic")
    batch = rb.sample()
    assert "priority_weight" in batch.keys()  # the loss weights its samples with it
    loss(batch)
    rb.update_tensordict_priority(batch)
    index = batch["index"]
    # the expected priorities, computed without the loss: |Q − y| per head, max over heads
    q, y = _expected_q_and_target(loss, batch)
    err = (q - y).abs().max(0).values
    tree = rb.sampler._sum_tree
    for b in range(n):
        assert tree[int(index[b])] == pytest.approx(float(err[b]) + 1e-8, rel=1e-5)
    # sampling follows the priorities: the most likely index is drawn most often
    counts = torch.zeros(n)
    for _ in range(50):
        counts.index_add_(0, rb.sample()["index"], torch.ones(n))
    p = torch.tensor([tree[i] for i in range(n)])
    p = p / p.sum()
    assert abs(counts / counts.sum() - p).max() < 0.06


# ------------------------------------------------------------------ guards
def test_q_term_is_finite_when_every_q_is_zero():
    """issue 20 item 5: with all rewards 0 (contact_scheme=none) the critic's Q tends to 0 and
    −η·Q_i / mean|Q_j| divides by ~0; a critic whose heads output exactly 0 gives 0, not NaN."""
    td = full_batch()
    loss = build("actor")
    with torch.no_grad():
        # zero the last layer of both heads (stacked params: the last Linear's weight and bias)
        last = str(len(loss.critic_loss.qvalue_network.q_net) - 1)
        keys = [
            k
            for k in loss.critic_loss.qvalue_network_params.keys(True, True)
            if k[:2] == ("q_net", last)
        ]
        assert len(keys) == 2
        for k in keys:
            loss.critic_loss.qvalue_network_params[k].zero_()
    out = seeded(loss, td)
    assert out["q_actor"] == 0
    assert out["loss_actor_q"] == 0 and out["loss_actor_q"].isfinite()
    (out["loss_actor_bc"] + out["loss_actor_q"]).backward()
    assert all(p.grad.isfinite().all() for p in loss.parameters())


def test_sizes_match_helpers():  # the batch the contract tests use (guards a helper change)
    td = full_batch()
    assert td["action"].shape == (B, T_P, ACT) and td["observation"].shape == (B, T_O, OBS)
    assert td["objective_contact"].shape == (B, CON) and T_R <= T_P

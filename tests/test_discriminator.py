"""Tests of discriminator.py: Eq. 1, Eq. 2, the buffers B^i and the multi-style container.

Hand-computed values carry their arithmetic in comments; the gradient penalty is checked
against central finite differences; one short real run trains the default discriminator.
"""
import io
import math

import pytest
import torch

from discriminator import (DiscConfig, MultiStyleDiscriminators, StyleDiscriminator, check_disc_config,
                           TransitionBuffer, descriptor, discriminator_loss,
                           gradient_penalty, style_reward)

torch.set_num_threads(1)


def gaussian_sampler(P, mean=0.0, seed=0):
    """A stand-in for M^i: sampler(K) -> (phi_s, phi_s_next), each (K, P)."""
    gen = torch.Generator().manual_seed(seed)

    def sample(k):
        s = mean + torch.randn(k, P, generator=gen)
        return s, s + 0.1 * torch.randn(k, P, generator=gen)
    return sample


def no_switch(n):
    return torch.zeros(n, dtype=torch.bool)


# --------------------------------------------------------------------------- Eq. 2
def test_eq2_style_reward_hand_values():
    D = torch.tensor([0.0, 2.0, -30.0, 50.0])
    r = style_reward(D, "amp_log")
    # D = 0:   sigmoid = 0.5, -log(1 - 0.5) = log 2 = 0.693147
    # D = 2:   sigmoid = 1 / (1 + e^-2) = 1 / 1.135335 = 0.880797; -log(0.119203) = 2.126928
    # D = -30: -log(1 - sigmoid) = log(1 + e^-30) ~= e^-30 = 9.3576e-14
    # D = 50:  log(1 + e^50) = 50 + log(1 + e^-50) ~= 50 (the naive form gives log(0) = inf)
    assert r[0].item() == pytest.approx(0.693147, abs=1e-6)
    assert r[1].item() == pytest.approx(2.126928, abs=1e-5)
    assert torch.isfinite(r).all()
    assert r[2].item() == pytest.approx(9.3576e-14, rel=1e-3)
    assert r[3].item() == pytest.approx(50.0, abs=1e-5)
    # the naive formula, written out, agrees in float64 wherever it does not overflow
    D = torch.linspace(-15, 15, 61, dtype=torch.float64)
    naive = -torch.log(1 - 1 / (1 + torch.exp(-D)))
    torch.testing.assert_close(style_reward(D), naive, rtol=1e-8, atol=1e-12)


def test_lsgan_reward_hand_values():
    D = torch.tensor([1.0, 0.0, 2.0, 3.0, -1.0, -5.0])
    # max(0, 1 - 0.25 (D - 1)^2): D = 1 -> 1; D = 0 or 2 -> 1 - 0.25 = 0.75;
    # D = 3 or -1 -> 1 - 0.25 * 4 = 0; D = -5 -> 1 - 0.25 * 36 = -8 -> clamped to 0
    expected = torch.tensor([1.0, 0.75, 0.75, 0.0, 0.0, 0.0])
    torch.testing.assert_close(style_reward(D, "lsgan"), expected)
    with pytest.raises(ValueError):
        style_reward(D, "bce")


def test_reward_zero_for_data_free_styles_and_switch_steps():
    P = 4
    cfg = DiscConfig(hidden=(16,), style_weight=2.5)
    m = MultiStyleDiscriminators(["walk", "stand"], [gaussian_sampler(P), None], P, cfg)
    phi, phi_next = torch.randn(4, P), torch.randn(4, P)
    style = torch.tensor([0, 1, 0, 1])
    switched = torch.tensor([False, False, True, False])
    r = m.reward(phi, phi_next, style, switched)  # (4,)
    # row 0: walk, not a switch -> 2.5 * softplus(D^walk(d_0)); computed here on its own
    with torch.no_grad():
        D0 = m.discs[0](descriptor(phi[:1], phi_next[:1]))
    assert r[0].item() == pytest.approx(2.5 * math.log1p(math.exp(D0.item())), rel=1e-6)
    assert r[0].item() > 0
    # rows 1, 3: data-free style; row 2: walk, but the step switches style -> all 0
    assert r[1:].tolist() == [0.0, 0.0, 0.0]
    # scoring never feeds the normaliser
    assert m.discs[0].normalizer.count.item() == 0


# --------------------------------------------------------------------------- Eq. 1
def linear_disc(w, b, var):
    """hidden=(): D(x) = w . x + b on the normalised x; normaliser variance set to `var`."""
    disc = StyleDiscriminator(phi_dim=len(w) // 2, cfg=DiscConfig(hidden=()))
    with torch.no_grad():
        disc.head.weight.copy_(torch.tensor([w]))
        disc.head.bias.fill_(b)
    # two rows -s, +s per dimension: mean 0, (population) variance s^2
    s = math.sqrt(var)
    disc.normalizer.update(torch.tensor([[-s] * len(w), [s] * len(w)]))
    return disc


def test_eq1_loss_and_its_gradient_on_a_linear_discriminator_by_hand():
    # P = 1, 2P = 2, w = (3, 4), b = 0.5, normaliser mean 0, variance 4 (std ~ 2).
    disc = linear_disc([3.0, 4.0], 0.5, var=4.0)
    zeros = torch.zeros(3, 2)  # raw d = 0 normalises to 0 -> D = b = 0.5 on both sides
    loss, diag = discriminator_loss(disc, zeros, zeros, w_gp=10.0)
    # grad_x D = w for every sample -> E||grad D||^2 = 9 + 16 = 25, taken w.r.t. the
    # NORMALISED input. W.r.t. raw input it would be 25 / (4 + 1e-4) = 6.2498.
    assert diag["grad_pen"] == pytest.approx(25.0, rel=1e-6)
    # L = (0.5 - 1)^2 + (0.5 + 1)^2 + 10/2 * 25 = 0.25 + 2.25 + 125 = 127.5
    assert loss.item() == pytest.approx(127.5, rel=1e-6)
    assert diag["d_data"] == pytest.approx(0.5) and diag["d_policy"] == pytest.approx(0.5)
    # accuracy: data D > 0 for all (1.0), policy D < 0 for none (0.0) -> 0.5
    assert diag["accuracy"] == pytest.approx(0.5)
    loss.backward()
    # dL/dw = 2 (D_M - 1) x_M + 2 (D_B + 1) x_B + (w_gp / 2) * 2 w = 0 + 0 + 10 (3, 4)
    torch.testing.assert_close(disc.head.weight.grad, torch.tensor([[30.0, 40.0]]))
    # dL/db = 2 (0.5 - 1) + 2 (0.5 + 1) = -1 + 3 = 2; the penalty does not depend on b
    assert disc.head.bias.grad.item() == pytest.approx(2.0)


def unit_normaliser(disc):
    """Normaliser mean 0, std sqrt(var + eps) = 1 exactly: normalised d = raw d."""
    norm = disc.normalizer
    norm.mean.zero_()
    norm.var.fill_(1.0 - norm.eps)
    norm.count.fill_(1.0)
    return disc


def one_unit_disc():
    """hidden=(1,): D(x) = 2 relu(x_1 + x_2) - 0.5 on the normalised x = d (P = 1, 2P = 2).
    Its gradient is 2 (1, 1) where x_1 + x_2 > 0 and 0 elsewhere, so a penalty taken on the
    wrong batch gives another number (a linear D has the same gradient everywhere)."""
    disc = unit_normaliser(StyleDiscriminator(phi_dim=1, cfg=DiscConfig(hidden=(1,))))
    with torch.no_grad():
        disc.trunk[0].weight.copy_(torch.tensor([[1.0, 1.0]]))
        disc.trunk[0].bias.zero_()
        disc.head.weight.copy_(torch.tensor([[2.0]]))
        disc.head.bias.fill_(-0.5)
    return disc


def test_eq1_with_different_data_and_policy_batches_by_hand():
    disc = one_unit_disc()
    d_data = torch.tensor([[1.0, 0.0], [0.0, 2.0]])      # x_1 + x_2 = 1, 2: the unit is on
    d_policy = torch.tensor([[-1.0, 0.0], [0.0, -3.0]])  # x_1 + x_2 = -1, -3: the unit is off
    loss, diag = discriminator_loss(disc, d_data, d_policy, w_gp=10.0)
    # D_M = 2 * (1, 2) - 0.5 = (1.5, 3.5); D_B = 2 * 0 - 0.5 = (-0.5, -0.5)
    assert diag["d_data"] == pytest.approx(2.5) and diag["d_policy"] == pytest.approx(-0.5)
    # penalty on M: |2 (1, 1)|^2 = 8 for both rows. (On B it would be 0, on both 4.)
    assert diag["grad_pen"] == pytest.approx(8.0)
    # Eq. 1: E_M[(D - 1)^2] = (0.5^2 + 2.5^2) / 2 = (0.25 + 6.25) / 2 = 3.25
    #        E_B[(D + 1)^2] = (0.5^2 + 0.5^2) / 2 = 0.25
    #        w_gp / 2 * 8 = 5 * 8 = 40          -> L = 3.25 + 0.25 + 40 = 43.5
    # targets swapped: E_M[(D + 1)^2] = (2.5^2 + 4.5^2) / 2 = 13.25, E_B[(D - 1)^2] = 1.5^2 = 2.25
    #                  -> 13.25 + 2.25 + 40 = 55.5; penalty on B: 3.25 + 0.25 + 0 = 3.5
    assert loss.item() == pytest.approx(43.5, rel=1e-6)
    # data D > 0 on both rows, policy D < 0 on both -> accuracy (1 + 1) / 2 = 1
    assert diag["accuracy"] == pytest.approx(1.0)
    loss.backward()
    # head weight v (= 2), with h = relu(x_1 + x_2): h_M = (1, 2), h_B = (0, 0)
    # dL/dv = 2 E_M[(D - 1) h] + 2 E_B[(D + 1) h] + w_gp/2 d/dv E_M[|v u|^2]
    #       = 2 (0.5 * 1 + 2.5 * 2) / 2 + 0 + 5 * d/dv (2 v^2) = 5.5 + 5 * 4 v = 5.5 + 40 = 45.5
    # (targets swapped: 2 (2.5 * 1 + 4.5 * 2) / 2 + 40 = 51.5; penalty on B: 5.5)
    assert disc.head.weight.grad.item() == pytest.approx(45.5, rel=1e-6)
    # the penalty on its own: 8 on the data batch, 0 on the policy batch
    assert gradient_penalty(disc, d_data).item() == pytest.approx(8.0)
    assert gradient_penalty(disc, d_policy).item() == 0.0


def test_update_trains_on_motion_data_as_data_and_the_buffer_as_policy(monkeypatch):
    # M^walk holds only 3s, B^walk only 1s: each D step must get the 3s as d_data (target +1,
    # penalised) and the 1s as d_policy (target -1)
    import discriminator
    P, K = 2, 8
    calls = []

    def spy(disc, d_data, d_policy, *args, **kw):
        calls.append((d_data.clone(), d_policy.clone()))
        return loss_fn(disc, d_data, d_policy, *args, **kw)
    loss_fn = discriminator.discriminator_loss
    monkeypatch.setattr(discriminator, "discriminator_loss", spy)
    threes = lambda k: (torch.full((k, P), 3.0), torch.full((k, P), 3.0))
    m = MultiStyleDiscriminators(["walk"], [threes], P, DiscConfig(hidden=(8,), batch_size=K, n_updates=2))
    m.store(torch.ones(5, P), torch.ones(5, P), torch.zeros(5, dtype=torch.long), no_switch(5))
    m.update()
    assert len(calls) == 2                                        # n_updates passes, one style
    for d_data, d_policy in calls:
        assert torch.equal(d_data, torch.full((K, 2 * P), 3.0))
        assert torch.equal(d_policy, torch.full((K, 2 * P), 1.0))


def test_instance_noise_adds_its_expected_variance_to_eq1_and_never_touches_the_reward():
    # Linear D on the normalised input: D(x + n) = w.x + b + w.n, and w.n ~ N(0, s^2 ||w||^2).
    # E[(D + w.n -/+ 1)^2] = (D -/+ 1)^2 + s^2 ||w||^2 on each source, so with s = 0.5,
    # w = (3, 4): each mean grows by 0.25 * 25 = 6.25, the loss by 12.5: 127.5 -> 140.0.
    # The penalty is unchanged (grad D = w everywhere). K = 400,000 noisy samples per source:
    # the standard error of each mean is ~ sqrt(2 * 6.25^2 / K) ~ 0.014.
    disc = linear_disc([3.0, 4.0], 0.5, var=4.0)
    zeros = torch.zeros(400_000, 2)
    torch.manual_seed(0)
    loss, diag = discriminator_loss(disc, zeros, zeros, w_gp=10.0, noise=0.5)
    assert loss.item() == pytest.approx(140.0, abs=0.1)
    assert diag["grad_pen"] == pytest.approx(25.0, rel=1e-6)
    # noise 0: the exact loss of Eq. 1, and torch's generator is not drawn from
    state = torch.get_rng_state()
    loss0, _ = discriminator_loss(disc, zeros[:3], zeros[:3], w_gp=10.0, noise=0.0)
    assert loss0.item() == pytest.approx(127.5, rel=1e-6)
    assert torch.equal(state, torch.get_rng_state())
    # the style reward scores the clean descriptor: the same with and without input_noise
    P = 3
    phi, phi_next = gaussian_sampler(P, seed=5)(16)
    style, sw = torch.zeros(16, dtype=torch.long), no_switch(16)
    rewards = []
    for noise in (0.0, 1.0):
        torch.manual_seed(0)
        cfg = DiscConfig(hidden=(8,), input_noise=noise)
        m = MultiStyleDiscriminators(["walk"], [gaussian_sampler(P)], P, cfg)
        rewards.append(m.reward(phi, phi_next, style, sw))
    torch.testing.assert_close(rewards[0], rewards[1])


def test_gradient_penalty_matches_central_finite_differences():
    torch.manual_seed(0)
    P, K, h = 3, 6, 1e-6
    disc = StyleDiscriminator(P, DiscConfig(hidden=(32, 16))).double()
    # non-trivial statistics, so normalised and raw inputs differ
    disc.normalizer.update(3.0 + 2.0 * torch.randn(200, 2 * P, dtype=torch.float64))
    d_raw = 3.0 + 2.0 * torch.randn(K, 2 * P, dtype=torch.float64)  # (K, 2P)
    x = disc.normalize(d_raw)  # (K, 2P)
    gp = gradient_penalty(disc, x).item()
    # central differences: dD/dx_j ~= (D(x + h e_j) - D(x - h e_j)) / 2h, all j in one batch
    eye = torch.eye(2 * P, dtype=torch.float64) * h  # (2P, 2P)
    with torch.no_grad():
        plus = disc.logits(x[:, None, :] + eye).reshape(K, 2 * P)
        minus = disc.logits(x[:, None, :] - eye).reshape(K, 2 * P)
    fd_grad = (plus - minus) / (2 * h)  # (K, 2P)
    fd_gp = fd_grad.pow(2).sum(-1).mean().item()
    assert gp == pytest.approx(fd_gp, rel=1e-6)
    # the loss uses exactly this penalty (on the normalised data batch)
    _, diag = discriminator_loss(disc, d_raw, d_raw, w_gp=10.0)
    assert diag["grad_pen"] == pytest.approx(fd_gp, rel=1e-6)
    # and a penalty taken w.r.t. RAW inputs would be a different number (grad / std)
    raw = d_raw.clone().requires_grad_(True)
    (g_raw,) = torch.autograd.grad(disc(raw).sum(), raw)
    assert abs(g_raw.pow(2).sum(-1).mean().item() - fd_gp) > 0.5 * fd_gp


def turning_sampler(P, turn, seed):
    """Pairs (s, s') with s ~ N(0, I) and s' = s rotated by `turn` rad in each plane of
    consecutive dimension pairs (plus noise 0.05). s and s' alone are N(0, I) for every
    turn, so only the pair tells "holding course" (turn 0) from "circling" (turn pi/2)."""
    gen = torch.Generator().manual_seed(seed)

    def sample(k):
        s = torch.randn(k, P, generator=gen)
        x, y = s[:, 0::2], s[:, 1::2]
        s_next = torch.empty_like(s)
        s_next[:, 0::2] = math.cos(turn) * x - math.sin(turn) * y
        s_next[:, 1::2] = math.sin(turn) * x + math.cos(turn) * y
        return s, s_next + 0.05 * torch.randn(k, P, generator=gen)
    return sample


@pytest.mark.slow
def test_default_discriminator_tells_straight_from_circling_within_40_updates():
    # Default settings ([1024, 512], lr 1e-3, w_gp 10) except K = 256, P = 50.
    # Measured here on held-out pairs: after 20 updates accuracy 0.997 but D only +0.21 / -0.28;
    # after 40, D +0.84 / -0.88, accuracy 1.0, loss 2.10 -> 0.42 (2 to 6 s on one core).
    torch.manual_seed(0)
    P = 50
    cfg = DiscConfig(batch_size=256, n_updates=40)
    m = MultiStyleDiscriminators(["walk"], [turning_sampler(P, 0.0, seed=1)], P, cfg)
    phi, phi_next = turning_sampler(P, math.pi / 2, seed=2)(4096)
    m.store(phi, phi_next, torch.zeros(4096, dtype=torch.long), no_switch(4096))
    disc = m.discs[0]
    held_data = descriptor(*turning_sampler(P, 0.0, seed=3)(1000))  # (1000, 2P)
    held_policy = descriptor(*turning_sampler(P, math.pi / 2, seed=4)(1000))
    with torch.no_grad():
        loss_before, _ = discriminator_loss(disc, held_data, held_policy)
    m.update()
    with torch.no_grad():
        D_data, D_policy = disc(held_data), disc(held_policy)
        loss_after, diag = discriminator_loss(disc, held_data, held_policy)
    assert diag["accuracy"] >= 0.9
    # Eq. 1 pulls D towards +1 on M and -1 on B
    assert D_data.mean().item() > 0.5 and D_policy.mean().item() < -0.5
    assert loss_after.item() < 0.5 * loss_before.item()
    # Eq. 2 then pays motion-data-like transitions more
    assert style_reward(D_data).mean() > 2 * style_reward(D_policy).mean()


# --------------------------------------------------------------------------- normaliser
def test_normaliser_sees_raw_descriptors_of_both_sources_and_freezes():
    P, K = 2, 8
    const_data = lambda k: (torch.full((k, P), 3.0), torch.full((k, P), 3.0))
    cfg = DiscConfig(hidden=(8,), batch_size=K, n_updates=1, normalizer_freeze_after=2 * K)
    m = MultiStyleDiscriminators(["walk"], [const_data], P, cfg)
    m.store(torch.ones(5, P), torch.ones(5, P), torch.zeros(5, dtype=torch.long), no_switch(5))
    m.update()
    norm = m.discs[0].normalizer
    # K rows of 3 (motion data) and K rows of 1 (policy), raw: mean 2,
    # variance ((3 - 2)^2 + (1 - 2)^2) / 2 = 1, count 2K = 16
    assert norm.count.item() == 16
    torch.testing.assert_close(norm.mean, torch.full((2 * P,), 2.0, dtype=torch.float64))
    torch.testing.assert_close(norm.var, torch.ones(2 * P, dtype=torch.float64))
    m.update()  # frozen: 16 >= freeze_after = 16
    assert norm.count.item() == 16


def test_running_statistics_equal_one_shot_statistics():
    torch.manual_seed(0)
    disc = StyleDiscriminator(3, DiscConfig(hidden=()))
    chunks = [5.0 + 3.0 * torch.randn(n, 6) for n in (1, 7, 64, 300)]
    for c in chunks:
        disc.normalizer.update(c)
    everything = torch.cat(chunks).double()  # (372, 6)
    torch.testing.assert_close(disc.normalizer.mean, everything.mean(0))
    torch.testing.assert_close(disc.normalizer.var, everything.var(0, unbiased=False))


# --------------------------------------------------------------------------- buffers
def test_fifo_buffer_wraps_and_keeps_the_last_rows_in_order():
    buf = TransitionBuffer(capacity=3, dim=1)
    for v in (1, 2, 3, 4, 5):
        buf.insert(torch.tensor([[float(v)]]))
    # 5 inserts into 3 rows: 4 and 5 overwrote 1 and 2 -> storage [4, 5, 3], oldest first 3, 4, 5
    assert len(buf) == 3
    assert buf.data.flatten().tolist() == [4.0, 5.0, 3.0]
    assert buf.contents().flatten().tolist() == [3.0, 4.0, 5.0]
    one_go = TransitionBuffer(capacity=3, dim=1)
    one_go.insert(torch.arange(1.0, 6.0)[:, None])  # a batch larger than the capacity
    assert one_go.contents().flatten().tolist() == [3.0, 4.0, 5.0]
    two_steps = TransitionBuffer(capacity=3, dim=1)
    two_steps.insert(torch.tensor([[1.0], [2.0]]))
    two_steps.insert(torch.tensor([[3.0], [4.0], [5.0]]))  # wraps inside one insert
    assert two_steps.contents().flatten().tolist() == [3.0, 4.0, 5.0]
    # uniform sampling draws only stored rows, also when K exceeds the size
    small = TransitionBuffer(capacity=10, dim=1)
    small.insert(torch.tensor([[7.0], [8.0]]))
    draws = small.sample(1000).flatten()
    assert set(draws.tolist()) == {7.0, 8.0}
    assert 0.4 < (draws == 7.0).float().mean().item() < 0.6  # 1000 fair coins: std 0.016


def test_transitions_land_in_their_own_styles_buffer_only():
    P = 2
    cfg = DiscConfig(hidden=(8,))
    m = MultiStyleDiscriminators(["walk", "duck", "stand"],
                                 [gaussian_sampler(P), gaussian_sampler(P), None], P, cfg)
    rows = torch.arange(6.0)[:, None].repeat(1, P)  # row j holds the value j
    style = torch.tensor([0, 1, 2, 0, 1, 0])
    switched = torch.tensor([False, False, False, False, True, False])
    m.store(rows, rows + 100, style, switched)
    # walk: rows 0, 3, 5; duck: row 1 (row 4 is a switch step); stand: no buffer at all
    walk = m.buffers[0].contents()
    assert walk[:, 0].tolist() == [0.0, 3.0, 5.0]
    assert walk[:, P].tolist() == [100.0, 103.0, 105.0]  # phi' sits in the second half
    assert m.buffers[1].contents()[:, 0].tolist() == [1.0]
    assert m.buffers[2] is None


# --------------------------------------------------------------------------- container
def test_reward_and_store_route_each_step_to_its_own_styles_discriminator():
    # two styles with data and unlike D's (linear, normalised d = raw d, P = 1, d = (phi, phi')):
    #   D^walk(d) = 2 phi,  D^duck(d) = 1 - phi';  "stand" is data-free
    P = 1
    m = MultiStyleDiscriminators(["walk", "stand", "duck"],
                                 [gaussian_sampler(P), None, gaussian_sampler(P)], P, DiscConfig(hidden=()))
    for i, w, b in ((0, [2.0, 0.0], 0.0), (2, [0.0, -1.0], 1.0)):
        unit_normaliser(m.discs[i])
        with torch.no_grad():
            m.discs[i].head.weight.copy_(torch.tensor([w]))
            m.discs[i].head.bias.fill_(b)
    phi = torch.tensor([[1.0], [0.0], [-1.0], [0.0], [1.0], [1.0], [0.0]])        # (7, 1)
    phi_next = torch.tensor([[0.0], [2.0], [0.0], [3.0], [0.0], [0.0], [2.0]])
    style = torch.tensor([0, 2, 2, 0, 1, 0, 2])
    switched = torch.tensor([False, False, False, False, False, True, True])
    r = m.reward(phi, phi_next, style, switched)
    # Eq. 2, softplus(D) = log(1 + e^D); in brackets what the other style's D would pay:
    #   row 0 walk (1, 0):  D^walk = 2      -> log(1 + e^2)  = 2.126928  (D^duck = 1: 1.313262)
    #   row 1 duck (0, 2):  D^duck = 1 - 2  -> log(1 + e^-1) = 0.313262  (D^walk = 0: 0.693147)
    #   row 2 duck (-1, 0): D^duck = 1 - 0  -> log(1 + e)    = 1.313262  (D^walk = -2: 0.126928)
    #   row 3 walk (0, 3):  D^walk = 0      -> log 2         = 0.693147  (D^duck = -2: 0.126928)
    #   row 4 stand: data-free -> 0; rows 5 (walk), 6 (duck): switch steps -> 0
    expected = [2.126928, 0.313262, 1.313262, 0.693147, 0.0, 0.0, 0.0]
    assert r.tolist() == pytest.approx(expected, abs=1e-6)
    # store files the same steps into their own buffers: walk rows 0, 3; duck rows 1, 2
    m.store(phi, phi_next, style, switched)
    assert m.buffers[0].contents().tolist() == [[1.0, 0.0], [0.0, 3.0]]
    assert m.buffers[2].contents().tolist() == [[0.0, 2.0], [-1.0, 0.0]]
    assert m.buffers[1] is None


def test_data_free_styles_have_no_parameters_and_update_skips_them_and_empty_buffers():
    P = 50
    calls = []

    def duck_sampler(k):
        calls.append(k)
        return gaussian_sampler(P)(k)
    cfg = DiscConfig(batch_size=64, n_updates=2)  # default [1024, 512] net
    m = MultiStyleDiscriminators(["walk", "stand", "duck"],
                                 [gaussian_sampler(P), None, duck_sampler], P, cfg)
    # one [1024, 512] net on 2P = 100 inputs:
    # 100 * 1024 + 1024 = 103424; 1024 * 512 + 512 = 524800; 512 + 1 = 513 -> 628737
    assert m.num_parameters() == 2 * 628737
    assert m.has_data == [True, False, True]
    assert m.discs[1] is None and m.optimizers[1] is None and m.buffers[1] is None
    # each own Adam holds exactly its own net's parameters, at the configured rate
    for disc, opt in ((m.discs[0], m.optimizers[0]), (m.discs[2], m.optimizers[2])):
        held = {id(p) for g in opt.param_groups for p in g["params"]}
        assert held == {id(p) for p in disc.parameters()}
        assert all(g["lr"] == cfg.learning_rate for g in opt.param_groups)
    duck_before = [p.clone() for p in m.discs[2].parameters()]
    walk_before = [p.clone() for p in m.discs[0].parameters()]
    m.store(torch.randn(10, P), torch.randn(10, P), torch.zeros(10, dtype=torch.long), no_switch(10))
    stats = m.update()
    names = ["loss", "grad_pen", "d_data", "d_policy", "accuracy"]
    assert set(stats) == {f"disc/walk/{n}" for n in names} | {"style/walk/reward"}
    assert calls == []  # duck's buffer is empty: its M^duck was never even sampled
    assert all(torch.equal(a, b) for a, b in zip(duck_before, m.discs[2].parameters()))
    assert m.discs[2].normalizer.count.item() == 0
    assert not all(torch.equal(a, b) for a, b in zip(walk_before, m.discs[0].parameters()))
    assert all(math.isfinite(v) for v in stats.values())


def test_state_dict_round_trip_gives_identical_rewards_and_updates():
    P, N = 3, 40
    # capacity 10 < 14 walk and 13 duck steps: both buffers have wrapped before saving
    cfg = DiscConfig(hidden=(32, 16), batch_size=16, n_updates=3, buffer_capacity=10)
    styles, style = ["walk", "stand", "duck"], torch.arange(N) % 3
    make = lambda: MultiStyleDiscriminators(
        styles, [gaussian_sampler(P, seed=5), None, gaussian_sampler(P, 1.0, seed=6)], P, cfg)
    torch.manual_seed(0)
    a = make()
    a.store(torch.randn(N, P), torch.randn(N, P), style, no_switch(N))
    a.update()
    blob = io.BytesIO()
    torch.save(a.state_dict(), blob)
    torch.manual_seed(123)  # b starts from other weights
    b = make()
    blob.seek(0)
    b.load_state_dict(torch.load(blob))
    phi, phi_next = torch.randn(N, P), torch.randn(N, P)
    torch.testing.assert_close(b.reward(phi, phi_next, style, no_switch(N)),
                               a.reward(phi, phi_next, style, no_switch(N)), rtol=0, atol=0)
    for i in (0, 2):
        assert torch.equal(a.buffers[i].contents(), b.buffers[i].contents())
    # the optimisers' moments came along too: the same draws give the same next update.
    # (fresh samplers in both, so the motion data batches are equal as well)
    a.samplers, b.samplers = make().samplers, make().samplers
    torch.manual_seed(7)
    stats_a = a.update()
    torch.manual_seed(7)
    stats_b = b.update()
    assert stats_a == stats_b
    torch.testing.assert_close(b.reward(phi, phi_next, style, no_switch(N)),
                               a.reward(phi, phi_next, style, no_switch(N)), rtol=0, atol=0)


# --------------------------------------------------------------------------- adaptive noise
def test_adaptive_noise_rises_for_a_d_too_strong_and_falls_for_one_too_weak():
    P, N = 4, 512
    cfg = DiscConfig(hidden=(32, 16), batch_size=64, n_updates=5, input_noise=0.5, learning_rate=1e-2,
                     adaptive_noise=True, noise_target=0.8, noise_step=0.1)
    torch.manual_seed(0)
    walk = torch.zeros(N, dtype=torch.long)
    # too strong: the policy's transitions sit 5 std away from the data's, accuracy ~1
    strong = MultiStyleDiscriminators(["walk"], [gaussian_sampler(P, seed=1)], P, cfg)
    policy = gaussian_sampler(P, mean=5.0, seed=2)(N)
    strong.store(*policy, walk, no_switch(N))
    logs = [strong.update()["disc/walk/noise"] for _ in range(5)]
    # once the fresh D has learned (two updates), +0.1 per update
    assert [b - a for a, b in zip(logs[1:], logs[2:])] == pytest.approx([0.1, 0.1, 0.1])
    # too weak: both sources are the same distribution, accuracy ~0.5 < 0.8
    weak = MultiStyleDiscriminators(["walk"], [gaussian_sampler(P, seed=3)], P, cfg)
    weak.store(*gaussian_sampler(P, seed=4)(N), walk, no_switch(N))
    logs = [weak.update()["disc/walk/noise"] for _ in range(7)]
    assert logs == pytest.approx([0.4, 0.3, 0.2, 0.1, 0.0, 0.0, 0.0])   # and never below 0
    # off: the noise stays input_noise and is not logged
    fixed = MultiStyleDiscriminators(["walk"], [gaussian_sampler(P, seed=1)], P,
                                     DiscConfig(hidden=(32, 16), batch_size=64, n_updates=5, input_noise=0.5))
    fixed.store(*policy, walk, no_switch(N))
    assert "disc/walk/noise" not in fixed.update() and fixed.noise == [0.5]
    # a resumed run continues from the adapted noise
    resumed = MultiStyleDiscriminators(["walk"], [gaussian_sampler(P, seed=1)], P, cfg)
    resumed.load_state_dict(strong.state_dict())
    assert resumed.noise == strong.noise
    with pytest.raises(ValueError, match="noise_target=0.5"):
        check_disc_config(DiscConfig(noise_target=0.5))

"""Tests of ppo.py: hand-computed GAE and losses, checks against independent references
(an explicit-sum GAE, torch.distributions, pooled statistics), and a short real run of PPO
on a point-mass task defined here in pure torch."""
import io
import math
import pathlib
import subprocess
import sys

import pytest
import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ppo import (  # noqa: E402
    PPO, Act, ObsNormalizer, PPOConfig, adaptive_lr, bootstrap_time_outs, check_ppo_config,
    compute_gae, export_actor, gaussian_entropy, gaussian_kl, gaussian_log_prob,
    normalize_advantages, surrogate_loss, value_loss,
)

torch.set_num_threads(1)


# ---------------------------------------------------------------------------------------
# A small continuous-control task: a 2-D point mass pushed by a force towards a random goal.
# obs = (position 2, velocity 2, goal 2), action = force in [-1, 1]^2.
# reward exp(-2 |goal - pos|): 1 at the goal, about 0.2 at the usual starting distance.
# Episodes end by failure (leaving the [-2, 2]^2 arena) or by time-out after 40 steps.
# ---------------------------------------------------------------------------------------
class PointMass:
    max_steps = 40

    def __init__(self, num_envs: int, seed: int):
        self.gen = torch.Generator().manual_seed(seed)
        self.pos = torch.zeros(num_envs, 2)
        self.vel = torch.zeros(num_envs, 2)
        self.goal = torch.zeros(num_envs, 2)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self._reset(torch.ones(num_envs, dtype=torch.bool))

    def _reset(self, mask):
        self.pos[mask] = 0.0
        self.vel[mask] = 0.0
        self.goal[mask] = torch.rand(int(mask.sum()), 2, generator=self.gen) * 2.0 - 1.0
        self.t[mask] = 0

    def obs(self):
        return torch.cat([self.pos, self.vel, self.goal], dim=1)  # (N, 6)

    def step(self, action):
        self.vel = 0.8 * self.vel + 0.1 * action.clamp(-1.0, 1.0)
        self.pos = self.pos + self.vel
        self.t += 1
        reward = torch.exp(-2.0 * (self.goal - self.pos).norm(dim=1))
        failed = self.pos.abs().amax(dim=1) > 2.0
        time_out = (self.t >= self.max_steps) & ~failed
        done = failed | time_out
        self._reset(done)
        return self.obs(), reward, done, time_out


def fill_rollout(ppo: PPO, env: PointMass, obs):
    """num_steps of act, env step, store; returns (last obs, actions of every step)."""
    taken = []
    for _ in range(ppo.cfg.num_steps):
        act = ppo.act(obs)
        next_obs, reward, done, time_out = env.step(act.actions)
        ppo.store(obs, act, reward, done, time_out)
        taken.append(act.actions)
        obs = next_obs
    return obs, torch.stack(taken)


def rollout_and_update(ppo: PPO, env: PointMass, obs):
    """One PPO iteration; returns (next obs, metrics, actions of every step)."""
    obs, taken = fill_rollout(ppo, env, obs)
    ppo.finish_rollout(obs)
    return obs, ppo.update(), taken


def evaluate(ppo: PPO, num_envs: int = 256, seed: int = 123) -> float:
    """Mean undiscounted return of the mean action over one episode per env."""
    env = PointMass(num_envs, seed)
    obs, total = env.obs(), torch.zeros(num_envs)
    alive = torch.ones(num_envs, dtype=torch.bool)
    for _ in range(PointMass.max_steps):
        obs, reward, done, _ = env.step(ppo.act_inference(obs))
        total += reward * alive
        alive &= ~done
    return total.mean().item()


def small_cfg(**kw):
    return PPOConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), **kw)


# ---------------------------------------------------------------------------------------
def test_config_defaults_follow_legged_gym():
    cfg = PPOConfig()
    assert (cfg.num_steps, cfg.num_epochs, cfg.num_minibatches) == (24, 5, 4)
    assert (cfg.learning_rate, cfg.schedule, cfg.desired_kl) == (1e-3, "adaptive", 0.01)
    assert (cfg.gamma, cfg.lam, cfg.clip_param) == (0.99, 0.95, 0.2)
    assert (cfg.value_coef, cfg.entropy_coef, cfg.max_grad_norm, cfg.init_std) == (1.0, 0.01, 1.0, 1.0)
    assert tuple(cfg.actor_hidden) == tuple(cfg.critic_hidden) == (512, 256, 128)


# --- GAE ---------------------------------------------------------------------------------
def test_gae_by_hand_with_termination_and_time_out():
    gamma, lam = 0.5, 0.5  # gamma * lam = 0.25
    # env 0: terminated (failure) after step 1.  env 1: timed out after step 0.
    raw_rewards = torch.tensor([[1.0, 1.0], [0.0, 1.0], [2.0, 1.0]])  # (T=3, N=2)
    values = torch.tensor([[2.0, 2.0], [1.0, 0.0], [4.0, 2.0]])
    dones = torch.tensor([[False, True], [True, False], [False, False]])
    time_outs = torch.tensor([[False, True], [False, False], [False, False]])
    last_values = torch.tensor([2.0, 4.0])

    rewards = bootstrap_time_outs(raw_rewards, values, time_outs, gamma)
    # only env 1 at t = 0 gains gamma V(s_0) = 0.5 * 2 = 1: r = 1 + 1 = 2
    assert torch.equal(rewards, torch.tensor([[1.0, 2.0], [0.0, 1.0], [2.0, 1.0]]))

    adv, ret = compute_gae(rewards, values, dones, last_values, gamma, lam)
    # env 0:
    #   t=2: delta = 2 + 0.5*2 - 4 = -1                        A = -1
    #   t=1: done, delta = 0 + 0 - 1 = -1                       A = -1 (nothing flows back)
    #   t=0: delta = 1 + 0.5*1 - 2 = -0.5                       A = -0.5 + 0.25*(-1) = -0.75
    # env 1:
    #   t=2: delta = 1 + 0.5*4 - 2 = 1                          A = 1
    #   t=1: delta = 1 + 0.5*2 - 0 = 2                          A = 2 + 0.25*1 = 2.25
    #   t=0: done (time-out), delta = 2 + 0 - 2 = 0             A = 0
    expected_adv = torch.tensor([[-0.75, 0.0], [-1.0, 2.25], [-1.0, 1.0]])
    # R = A + V: env 0: -0.75+2, -1+1, -1+4;  env 1: 0+2, 2.25+0, 1+2
    expected_ret = torch.tensor([[1.25, 2.0], [0.0, 2.25], [3.0, 3.0]])
    torch.testing.assert_close(adv, expected_adv)
    torch.testing.assert_close(ret, expected_ret)


def test_store_applies_time_out_bootstrap():
    cfg = small_cfg(num_steps=1, gamma=0.5)
    ppo = PPO(6, 2, 2, cfg)
    obs = torch.zeros(2, 6)
    act = Act(torch.zeros(2, 2), torch.zeros(2), torch.tensor([3.0, 3.0]),
              torch.zeros(2, 2), torch.ones(2, 2))
    ppo.store(obs, act, torch.tensor([1.0, 1.0]), torch.tensor([True, True]),
              torch.tensor([False, True]))
    # env 0 failed: r = 1.  env 1 timed out: r = 1 + 0.5 * 3 = 2.5
    torch.testing.assert_close(ppo.storage.rewards[0], torch.tensor([1.0, 2.5]))
    with pytest.raises(RuntimeError):
        ppo.store(obs, act, torch.ones(2), torch.ones(2, dtype=torch.bool), torch.ones(2, dtype=torch.bool))


def test_gae_matches_explicit_discounted_sum():
    # reference: A_t = sum_l (gamma lam)^l delta_{t+l}, stopping after the first done,
    # written as a forward double loop per env instead of the backward recursion
    g = torch.Generator().manual_seed(0)
    T, N, gamma, lam = 7, 5, 0.9, 0.8
    rewards, values = torch.randn(T, N, generator=g), torch.randn(T, N, generator=g)
    dones = torch.rand(T, N, generator=g) < 0.25
    last = torch.randn(N, generator=g)
    adv, ret = compute_gae(rewards, values, dones, last, gamma, lam)
    expected = torch.zeros(T, N)
    for n in range(N):
        for t in range(T):
            total, weight = 0.0, 1.0
            for k in range(t, T):
                v_next = last[n] if k == T - 1 else values[k + 1, n]
                delta = rewards[k, n] + gamma * v_next * (not dones[k, n]) - values[k, n]
                total += weight * delta
                if dones[k, n]:
                    break
                weight *= gamma * lam
            expected[t, n] = total
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + values)


# --- losses ------------------------------------------------------------------------------
def test_surrogate_equals_unclipped_at_ratio_one():
    g = torch.Generator().manual_seed(1)
    old = torch.randn(16, generator=g)
    adv = torch.randn(16, generator=g)
    lp_a = old.clone().requires_grad_(True)
    lp_b = old.clone().requires_grad_(True)
    clipped = surrogate_loss(lp_a, old, adv, 0.2)
    unclipped = -(torch.exp(lp_b - old) * adv).mean()
    clipped.backward()
    unclipped.backward()
    torch.testing.assert_close(clipped, unclipped)
    # d/dlp of -(r A)/M at r = 1 is -A/M
    torch.testing.assert_close(lp_a.grad, -adv / 16)
    torch.testing.assert_close(lp_a.grad, lp_b.grad)


def test_surrogate_gradient_vanishes_where_clipped():
    old = torch.zeros(4)
    ratios = torch.tensor([1.5, 0.5, 0.5, 1.5])
    adv = torch.tensor([1.0, -1.0, 1.0, -1.0])
    lp = torch.log(ratios).requires_grad_(True)
    loss = surrogate_loss(lp, old, adv, 0.2)
    loss.backward()
    # objective terms min(r A, clip(r) A):
    #   0: A=+1, r=1.5: min(1.5, 1.2) = 1.2   clipped   -> grad 0
    #   1: A=-1, r=0.5: min(-0.5, -0.8) = -0.8 clipped  -> grad 0
    #   2: A=+1, r=0.5: min(0.5, 0.8) = 0.5   unclipped -> dL/dlp = -(r A)/4 = -0.125
    #   3: A=-1, r=1.5: min(-1.5, -1.2) = -1.5 unclipped -> dL/dlp = -(r A)/4 = +0.375
    # loss = -(1.2 - 0.8 + 0.5 - 1.5) / 4 = 0.15
    torch.testing.assert_close(loss, torch.tensor(0.15))
    torch.testing.assert_close(lp.grad, torch.tensor([0.0, 0.0, -0.125, 0.375]))


def test_value_loss_by_hand():
    old, ret = torch.zeros(2), torch.ones(2)
    values = torch.tensor([0.5, 0.1])
    # 0: V=0.5 moved 0.5 > 0.2: V_clip = 0.2; max((0.5-1)^2, (0.2-1)^2) = max(0.25, 0.64) = 0.64
    # 1: V=0.1 inside the clip: (0.1-1)^2 = 0.81 both ways
    # mean = (0.64 + 0.81) / 2 = 0.725
    torch.testing.assert_close(value_loss(values, old, ret, 0.2), torch.tensor(0.725))
    # unclipped (stable-baselines3): ((0.5-1)^2 + (0.1-1)^2) / 2 = (0.25 + 0.81) / 2 = 0.53
    torch.testing.assert_close(value_loss(values, old, ret, 0.2, clipped=False), torch.tensor(0.53))
    # far from its target the clip freezes V: V_old = 0, R = 100, V = 5 moved past 0.2, so the
    # loss is (0.2 - 100)^2 and its gradient in V is 0; unclipped it is 2 (5 - 100) = -190
    v = torch.tensor([5.0], requires_grad=True)
    value_loss(v, torch.zeros(1), torch.full((1,), 100.0), 0.2).backward()
    assert v.grad.item() == 0.0
    v.grad = None
    value_loss(v, torch.zeros(1), torch.full((1,), 100.0), 0.2, clipped=False).backward()
    assert v.grad.item() == pytest.approx(-190.0)


def test_advantage_normalisation_per_roll_out_or_per_mini_batch():
    # [1, 2, 3]: mean 2, unbiased std sqrt(((1-2)^2 + 0 + (3-2)^2) / 2) = 1 -> [-1, 0, 1]
    torch.testing.assert_close(normalize_advantages(torch.tensor([1.0, 2.0, 3.0])),
                               torch.tensor([-1.0, 0.0, 1.0]), atol=1e-6, rtol=0)
    env = PointMass(16, seed=5)
    for mode in ("rollout", "minibatch"):
        ppo = PPO(6, 2, 16, small_cfg(num_steps=8, advantage_norm=mode))
        obs, _ = fill_rollout(ppo, env, env.obs())
        ppo.finish_rollout(obs)
        s = ppo.storage
        raw, _ = compute_gae(s.rewards, s.values, s.dones, ppo.actor_critic.value(ppo._normalize(obs)).detach(),
                             0.99, 0.95)
        # per roll-out the stored advantages are already scaled; per mini-batch update() scales
        # each mini-batch, so the stored ones are GAE's own
        expected = normalize_advantages(raw) if mode == "rollout" else raw
        torch.testing.assert_close(s.advantages, expected)
        assert math.isfinite(ppo.update()["losses/surrogate"])
    with pytest.raises(ValueError, match="advantage_norm='batch'"):
        check_ppo_config(small_cfg(advantage_norm="batch"))


def test_adam_eps_reaches_the_optimiser():
    assert PPO(6, 2, 4, small_cfg()).optimizer.param_groups[0]["eps"] == 1e-8      # PyTorch's, rsl_rl
    assert PPO(6, 2, 4, small_cfg(adam_eps=1e-5)).optimizer.param_groups[0]["eps"] == 1e-5
    with pytest.raises(ValueError, match="adam_eps=0"):
        check_ppo_config(small_cfg(adam_eps=0))


def test_orthogonal_init_gains_on_the_built_network():
    net = PPO(6, 2, 4, small_cfg(orthogonal_init=True, activation="tanh")).actor_critic
    def linears(m):
        return [layer for layer in m if isinstance(layer, torch.nn.Linear)]
    for module, last_gain in ((net.actor, 0.01), (net.critic, 1.0)):
        layers = linears(module)
        assert all(isinstance(m, torch.nn.Tanh) for m in module if not isinstance(m, torch.nn.Linear))
        for layer, gain in zip(layers, [2 ** 0.5] * (len(layers) - 1) + [last_gain]):
            w = layer.weight.detach()                       # (out, in): orthogonal rows or columns
            gram = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
            torch.testing.assert_close(gram, gain ** 2 * torch.eye(gram.shape[0]), atol=1e-5, rtol=0)
            assert torch.all(layer.bias == 0)
    # the default stays PyTorch's (rsl_rl): ELU, and the biases are not zero
    default = PPO(6, 2, 4, small_cfg()).actor_critic
    assert isinstance(default.actor[1], torch.nn.ELU) and linears(default.actor)[0].bias.abs().sum() > 0


def test_normaliser_clip_limits_the_normalised_observations():
    norm = ObsNormalizer(2, eps=1e-8, clip=3.0)
    norm.update(torch.tensor([[0.0, 0.0], [2.0, 2.0]]))   # mean 1, std 1
    # (10 - 1) / 1 = 9 -> 3;  (-1 - 1) / 1 = -2 stays
    torch.testing.assert_close(norm(torch.tensor([[10.0, -1.0]])), torch.tensor([[3.0, -2.0]]))


def test_gaussian_helpers_match_torch_distributions():
    g = torch.Generator().manual_seed(2)
    mu0, mu1 = torch.randn(8, 3, generator=g), torch.randn(8, 3, generator=g)
    s0, s1 = torch.rand(8, 3, generator=g) + 0.2, torch.rand(8, 3, generator=g) + 0.2
    a = torch.randn(8, 3, generator=g)
    p0, p1 = torch.distributions.Normal(mu0, s0), torch.distributions.Normal(mu1, s1)
    torch.testing.assert_close(gaussian_kl(mu0, s0, mu1, s1),
                               torch.distributions.kl_divergence(p0, p1).sum(-1))
    torch.testing.assert_close(gaussian_log_prob(a, mu0, s0), p0.log_prob(a).sum(-1))
    torch.testing.assert_close(gaussian_entropy(s0), p0.entropy().sum(-1))


# --- learning-rate schedule --------------------------------------------------------------
def test_adaptive_lr_direction_and_bounds():
    target = 0.01
    assert adaptive_lr(1e-3, 0.03, target) == pytest.approx(1e-3 / 1.5)  # kl > 2 target
    assert adaptive_lr(1e-3, 0.004, target) == pytest.approx(1.5e-3)  # kl < target / 2
    assert adaptive_lr(1e-3, 0.01, target) == 1e-3  # inside the band: unchanged
    assert adaptive_lr(1e-3, 0.0, target) == 1e-3  # no measurement: unchanged
    assert adaptive_lr(1e-2, 0.001, target) == 1e-2  # 1.5e-2 clamped to 1e-2
    assert adaptive_lr(1e-5, 1.0, target) == 1e-5  # 6.7e-6 clamped to 1e-5
    g = torch.Generator().manual_seed(3)
    lr = 1e-3
    for kl in (torch.rand(500, generator=g) * 0.05).tolist():
        lr = adaptive_lr(lr, kl, target)
        assert 1e-5 <= lr <= 1e-2


def test_update_schedules_and_metrics():
    env = PointMass(16, seed=4)
    fixed = PPO(6, 2, 16, small_cfg(schedule="fixed", learning_rate=3e-4))
    _, m, _ = rollout_and_update(fixed, env, env.obs())
    assert m["policy/learning_rate"] == 3e-4
    assert set(m) == {"losses/value", "losses/surrogate", "losses/entropy", "policy/kl",
                      "policy/learning_rate", "policy/std", "policy/clip_fraction"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in m.values())
    # lr_max = 10 is outside the usual clamp, so a huge lr must be cut by the KL rule
    adaptive = PPO(6, 2, 16, small_cfg(learning_rate=0.1, lr_max=10.0))
    _, m, _ = rollout_and_update(adaptive, env, env.obs())
    assert m["policy/learning_rate"] < 0.1
    assert adaptive.optimizer.param_groups[0]["lr"] == m["policy/learning_rate"]


def test_runs_and_exports_without_normalizer(tmp_path):
    env = PointMass(16, seed=13)
    ppo = PPO(6, 2, 16, small_cfg(normalize_obs=False, num_steps=4))
    _, m, _ = rollout_and_update(ppo, env, env.obs())
    assert all(math.isfinite(v) for v in m.values())
    obs = env.obs() * 3.0
    torch.testing.assert_close(ppo.act_inference(obs), ppo.actor_critic.actor(obs))
    export_actor(ppo, str(tmp_path / "actor.pt"))
    torch.testing.assert_close(torch.jit.load(str(tmp_path / "actor.pt"))(obs),
                               ppo.act_inference(obs), rtol=0, atol=1e-6)


def test_entropy_bonus_widens_the_policy():
    # dH/dlog_sigma = 1 per action, so c_2 = 0.5 gives log_std a steady push upwards that
    # outweighs the surrogate's noisy pull (|normalised A| ~ 1, averaged over 96 samples)
    stds = {}
    for c2 in (0.0, 0.5):
        env = PointMass(16, seed=12)
        ppo = PPO(6, 2, 16, small_cfg(seed=3, schedule="fixed", entropy_coef=c2))
        stds[c2] = rollout_and_update(ppo, env, env.obs())[1]["policy/std"]
    # 20 Adam steps of about lr = 1e-3 each: log_std rises by up to 0.02, std to ~1.02
    # (measured here: 1.0198 with c_2 = 0.5, 0.9852 with c_2 = 0)
    assert stds[0.5] > 1.01
    assert stds[0.5] > stds[0.0] + 0.01


# --- observation normaliser --------------------------------------------------------------
def test_normalizer_matches_pooled_statistics():
    g = torch.Generator().manual_seed(5)
    chunks = [torch.randn(n, 3, generator=g) * torch.tensor([1.0, 5.0, 0.1]) + 7.0
              for n in (1, 13, 40)]
    norm = ObsNormalizer(3, eps=1e-2)
    for c in chunks:
        norm.update(c)
    data = torch.cat(chunks)
    torch.testing.assert_close(norm.mean, data.mean(0))
    torch.testing.assert_close(norm.var, data.var(0, unbiased=False))
    assert int(norm.count) == 54
    x = torch.randn(4, 3, generator=g)
    torch.testing.assert_close(norm(x), (x - data.mean(0)) / (data.std(0, unbiased=False) + 1e-2))
    assert {"mean", "var", "count"} <= set(norm.state_dict())    # saved with the model


def test_normalizer_updates_only_in_train_mode_and_stored_log_probs_are_consistent():
    env = PointMass(8, seed=6)
    ppo = PPO(6, 2, 8, small_cfg(num_steps=5))
    offset = torch.tensor([10.0, -3.0, 0.0, 0.0, 5.0, 5.0])  # obs far from zero mean
    ppo.eval_mode()
    ppo.act(env.obs() + offset)
    assert int(ppo.actor_critic.normalizer.count) == 0
    ppo.train_mode()
    obs = env.obs() + offset
    for _ in range(5):
        act = ppo.act(obs)
        nobs, r, d, to = env.step(act.actions)
        ppo.store(obs, act, r, d, to)
        obs = nobs + offset
    assert int(ppo.actor_critic.normalizer.count) == 40  # 5 steps x 8 envs
    # every stored (normalised obs, action) must give back the log-prob seen at act time,
    # although the normaliser moved between steps: the first PPO ratio is exactly 1
    s = ppo.storage
    mu, sigma = ppo.actor_critic.mean_std(s.obs.reshape(40, 6))
    lp = gaussian_log_prob(s.actions.reshape(40, 2), mu, sigma)
    torch.testing.assert_close(lp, s.log_prob.reshape(40), rtol=0, atol=1e-5)
    torch.testing.assert_close(ppo.actor_critic.value(s.obs.reshape(40, 6)),
                               s.values.reshape(40), rtol=0, atol=1e-5)


# --- a short real run --------------------------------------------------------------------
@pytest.mark.slow
def test_ppo_learns_point_mass():
    # Measured on PPO seeds 0-5 (env seed = PPO seed + 1000) with this set-up: untrained
    # 2.5 .. 6.9; after 30 iterations 31.0 .. 35.3, after 40 32.6 .. 35.6 (40 would mean
    # sitting on the goal from the first step). The thresholds 12 and 25 leave wide margins.
    # 40 iterations of 64 envs x 24 steps take 6-8 s on one core.
    torch.manual_seed(0)
    env = PointMass(64, seed=1000)
    ppo = PPO(6, 2, 64, small_cfg(seed=0))
    untrained = evaluate(ppo)
    obs = env.obs()
    for _ in range(40):
        obs, metrics, _ = rollout_and_update(ppo, env, obs)
    trained = evaluate(ppo)
    assert untrained < 12.0, untrained
    assert trained > 25.0, (untrained, trained)
    assert metrics["policy/std"] < 1.0  # exploration noise shrank from init_std = 1


# --- deployment and checkpoints ----------------------------------------------------------
@pytest.mark.slow
def test_exported_actor_matches_act_inference(tmp_path):
    env = PointMass(32, seed=7)
    ppo = PPO(6, 2, 32, small_cfg(num_steps=8))
    offset = torch.tensor([1.0, 2.0, 0.0, 0.0, -4.0, 3.0])
    obs = env.obs() + offset
    for _ in range(8):  # give the normaliser statistics far from identity
        act = ppo.act(obs)
        obs = env.step(act.actions)[0] + offset
    path = tmp_path / "actor.pt"
    export_actor(ppo, str(path))
    probe = torch.randn(20, 6, generator=torch.Generator().manual_seed(8)) + offset
    torch.save(probe, tmp_path / "probe.pt")
    expected = ppo.act_inference(probe)
    assert not torch.allclose(expected, ppo.actor_critic.actor(probe))  # normaliser matters
    torch.testing.assert_close(torch.jit.load(str(path))(probe), expected, rtol=0, atol=1e-6)
    # in a fresh interpreter, run from the tmp folder with the repository off sys.path
    code = ("import sys, torch; m = torch.jit.load('actor.pt'); "
            "torch.save(m(torch.load('probe.pt')), 'out.pt'); "
            "assert 'ppo' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True,
                   env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    torch.testing.assert_close(torch.load(tmp_path / "out.pt"), expected, rtol=0, atol=1e-6)


def test_state_dict_round_trip_resumes_exactly():
    env = PointMass(16, seed=9)
    original = PPO(6, 2, 16, small_cfg(seed=1))
    obs = env.obs()
    for _ in range(2):
        obs, _, _ = rollout_and_update(original, env, obs)
    buffer = io.BytesIO()
    torch.save(original.state_dict(), buffer)
    buffer.seek(0)
    resumed = PPO(6, 2, 16, small_cfg(seed=2))  # other seed: different weights and noise
    probe = torch.randn(5, 6, generator=torch.Generator().manual_seed(10))
    assert not torch.equal(resumed.act_inference(probe), original.act_inference(probe))
    resumed.load_state_dict(torch.load(buffer))
    assert torch.equal(resumed.act_inference(probe), original.act_inference(probe))
    # the same next iteration on two copies of the same environment
    env_a, env_b = PointMass(16, seed=11), PointMass(16, seed=11)
    _, m_a, acts_a = rollout_and_update(original, env_a, env_a.obs())
    _, m_b, acts_b = rollout_and_update(resumed, env_b, env_b.obs())
    assert torch.equal(acts_a, acts_b)
    assert m_a == m_b
    for p_a, p_b in zip(original.actor_critic.state_dict().values(),
                        resumed.actor_critic.state_dict().values()):
        assert torch.equal(p_a, p_b)


def test_sb3_style_names_real_fields_each_changed_from_its_default():
    from dataclasses import fields
    import ppo
    defaults = {f.name: f.default for f in fields(PPOConfig)}
    assert set(ppo.SB3_STYLE) <= set(defaults)
    assert all(defaults[k] != v for k, v in ppo.SB3_STYLE.items()), ppo.SB3_STYLE
    ppo.check_ppo_config(PPOConfig(**ppo.SB3_STYLE))                 # a runnable configuration



def test_a_saved_config_with_a_retired_setting_loads_only_at_the_value_now_run():
    from dataclasses import asdict
    import ppo
    saved = asdict(small_cfg())
    saved["actor_hidden"] = list(saved["actor_hidden"])            # as JSON gives it back
    assert ppo.config_from_dict(saved) == small_cfg()
    # checkpoints of the version with per-group stds hold num_std_groups; 1 is what runs now
    assert ppo.config_from_dict({**saved, "num_std_groups": 1}) == small_cfg()
    with pytest.raises(ValueError, match=r"ppo.num_std_groups=3: this version has no such setting"):
        ppo.config_from_dict({**saved, "num_std_groups": 3})
    # and those of the version with a std ceiling hold max_std; 0 (no ceiling) is what runs now
    assert ppo.config_from_dict({**saved, "max_std": 0.0}) == small_cfg()
    with pytest.raises(ValueError, match=r"ppo.max_std=0.1: this version has no such setting"):
        ppo.config_from_dict({**saved, "max_std": 0.1})
    with pytest.raises(TypeError, match="no_such_field"):          # an unknown name is not retired
        ppo.config_from_dict({**saved, "no_such_field": 1})


def test_the_loaders_refuse_what_is_not_a_checkpoint_or_a_shipped_policy_in_one_line(tmp_path):
    import json
    import random
    from dataclasses import asdict
    import ppo
    noise = tmp_path / "checkpoint.pt"
    noise.write_bytes(random.Random(0).randbytes(4096))
    foreign = tmp_path / "foreign.pt"
    torch.save({"iteration": 3, "ppo": {}}, foreign)                 # a dict lacking "config"
    listed = tmp_path / "listed.pt"
    torch.save([1, 2, 3], listed)                                    # not a dict at all
    cases = {noise: f"{noise}: not a readable checkpoint (", tmp_path / "none.pt": "no checkpoint at",
             foreign: f"{foreign}: not a multiamp checkpoint (it lacks ['config'])",
             listed: "it lacks ['config', 'iteration', 'ppo']"}
    for path, message in cases.items():
        with pytest.raises(ppo.CheckpointError) as err:
            ppo.load_run(path)
        assert message in str(err.value) and "\n" not in str(err.value)
    # settings that are no PPOConfig, weights of another network: named, in one line
    with pytest.raises(ppo.CheckpointError, match=r"^checkpoint settings: .*no_such_field"):
        ppo.agent_from({"config": {"ppo": {"no_such_field": 1}}, "ppo": {}}, 6, 2)
    other = PPO(7, 2, 1, small_cfg())                                 # 7 observations, not 6
    state = {"config": {"ppo": asdict(small_cfg())}, "ppo": other.state_dict()}
    with pytest.raises(ppo.CheckpointError, match=r"^checkpoint weights do not fit its settings \(RuntimeError"):
        ppo.agent_from(state, 6, 2)
    # a shipped policy: both files needed; random bytes for TorchScript, a policy.json without "config"
    shipped = tmp_path / "ship" / "policy.pt"
    shipped.parent.mkdir()
    shipped.write_bytes(noise.read_bytes())
    with pytest.raises(ppo.CheckpointError, match="needs policy.pt and policy.json"):
        ppo.load_policy(shipped, 6, 2)
    (shipped.parent / "policy.json").write_text(json.dumps({"iteration": 1}))
    with pytest.raises(ppo.CheckpointError, match=r"policy.pt: not a shipped policy \("):
        ppo.load_policy(shipped, 6, 2)
    export_actor(PPO(6, 2, 1, small_cfg()), str(shipped))
    with pytest.raises(ppo.CheckpointError, match=r"not a shipped policy \(KeyError: 'config'\)"):
        ppo.load_policy(shipped, 6, 2)


def test_the_loaders_give_back_the_saved_agent_and_the_exported_actor(tmp_path):
    import json
    from dataclasses import asdict
    import ppo
    agent = PPO(6, 2, 1, small_cfg())
    agent.actor_critic.normalizer.update(torch.randn(64, 6) * 3 + 1)
    path = tmp_path / "checkpoint.pt"
    torch.save({"iteration": 7, "ppo": agent.state_dict(), "config": {"ppo": asdict(small_cfg())}}, path)
    act, config, iteration = ppo.load_policy(path, 6, 2)
    probe = torch.randn(5, 6)
    assert iteration == 7 and config["ppo"]["num_steps"] == small_cfg().num_steps
    assert torch.equal(act(probe), agent.act_inference(probe))
    export_actor(agent, str(tmp_path / "policy.pt"))
    (tmp_path / "policy.json").write_text(json.dumps({"iteration": 7, "config": config}))
    act, _, iteration = ppo.load_policy(tmp_path / "policy.pt", 6, 2)
    torch.testing.assert_close(act(probe.double()), agent.act_inference(probe), rtol=0, atol=1e-6)
    assert iteration == 7 and not act(probe).requires_grad


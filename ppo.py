"""Proximal Policy Optimisation for Multi-AMP, in the form the paper's lab uses (rsl_rl).

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors
in Reinforcement Learning" (arXiv:2203.14912). Sec. II: the policy pi is trained with PPO on
r = r_task + r_style; Algorithm 1 line "update pi with PPO". The style reward is computed
elsewhere (discriminator.py); this file only sees a reward per env and step.
Algorithm: Schulman et al. 2017, "Proximal Policy Optimization Algorithms" (clipped
surrogate, Eq. 7; combined objective, Eq. 9) and Schulman et al. 2016, "High-Dimensional
Continuous Control Using Generalized Advantage Estimation" (GAE, Eq. 16).

What is here, top to bottom:
  PPOConfig        settings, each default's source named (legged_gym = its PPO config
                   for ANYmal C; rsl_rl = the PPO code legged_gym runs); SB3_STYLE, the
                   changes that make it stable-baselines3's PPO
  plain functions  bootstrap_time_outs, compute_gae, normalize_advantages, surrogate_loss, value_loss,
                   gaussian_kl, adaptive_lr -- the math, callable alone by tests
  ObsNormalizer    running mean / std of raw observations (buffers, saved with the model)
  ActorCritic      two ELU MLPs and a state-independent log std
  RolloutStorage   T steps x N envs of one roll-out
  PPO              act -> store (T times) -> finish_rollout -> update
  export_actor     actor + normaliser as a TorchScript file returning the mean action
  load_run, agent_from, load_policy
                   a training checkpoint or a shipped policy read back, CheckpointError
                   (one line naming the file) for anything else

Choices worth knowing:
  - Advantages are normalised once per roll-out (over all T x N samples), as the rsl_rl
    version legged_gym pins does; advantage_norm="minibatch" does it per mini-batch.
  - Observations are stored already normalised, with the statistics act() used, so at the
    first mini-batch the probability ratio is exactly 1.
  - The learning rate adapts before every mini-batch step (rsl_rl), from the KL between
    the roll-out policy and the current one on that mini-batch.
  - The std is learned as log std (a plain std parameter can step below zero).
  - All randomness (action noise, mini-batch order) comes from one torch.Generator owned by
    PPO and saved in state_dict, so a resumed run repeats the original bit for bit.

Left out: recurrent policies, symmetry losses, observation clipping (legged_gym clips raw
observations at 100 inside the environment), multi-GPU, any logger (update() returns a dict).

Imports: torch and the standard library only, so the file can be copied alone.

Dimensions used in shape comments:
  N envs   T steps per roll-out   O observations   A actions
  B = T N samples per roll-out    M = B / num_minibatches samples per mini-batch
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import torch
import torch.nn as nn

@dataclass
class PPOConfig:
    num_steps: int = 24
    """T, roll-out length per env (legged_gym num_steps_per_env)."""
    num_epochs: int = 5
    """passes over each roll-out (legged_gym num_learning_epochs)."""
    num_minibatches: int = 4
    """mini-batches per epoch (legged_gym)."""
    learning_rate: float = 1e-3
    """initial Adam learning rate (legged_gym)."""
    schedule: str = "adaptive"
    """"adaptive" (KL-driven learning rate, legged_gym) or "fixed"."""
    desired_kl: float = 0.01
    """KL target of the adaptive schedule (legged_gym)."""
    lr_factor: float = 1.5
    """the adaptive schedule divides / multiplies lr by this (rsl_rl)."""
    lr_min: float = 1e-5
    """lower clamp of the adaptive learning rate (rsl_rl)."""
    lr_max: float = 1e-2
    """upper clamp of the adaptive learning rate (rsl_rl)."""
    gamma: float = 0.99
    """discount (legged_gym)."""
    lam: float = 0.95
    """GAE lambda (legged_gym)."""
    clip_param: float = 0.2
    """epsilon of the clipped surrogate and of the clipped value loss (legged_gym)."""
    value_coef: float = 1.0
    """c_1, weight of the value loss (legged_gym value_loss_coef)."""
    entropy_coef: float = 0.01
    """c_2, weight of the entropy bonus (legged_gym)."""
    max_grad_norm: float = 1.0
    """global gradient-norm clip (legged_gym)."""
    init_std: float = 1.0
    """initial action std, same for every action (legged_gym)."""
    actor_hidden: tuple = (512, 256, 128)
    """actor MLP widths (legged_gym, rough terrain)."""
    critic_hidden: tuple = (512, 256, 128)
    """critic MLP widths (legged_gym)."""
    normalize_obs: bool = True
    """running mean/std observation normaliser (rsl_rl EmpiricalNormalization; legged_gym
    itself scales observations by hand instead)."""
    obs_norm_eps: float = 1e-2
    """added to the std before dividing (rsl_rl EmpiricalNormalization; stable-baselines3's
    VecNormalize: 1e-8, inside the square root)."""
    obs_clip: float = 0.0
    """> 0: normalised observations clipped to +-obs_clip (stable-baselines3 VecNormalize: 10);
    0: no clip (rsl_rl)."""
    activation: str = "elu"
    """between hidden layers: "elu" (rsl_rl, legged_gym) or "tanh" (stable-baselines3, CleanRL)."""
    orthogonal_init: bool = False
    """True: orthogonal weights, zero biases, gain sqrt(2) on hidden layers, 0.01 on the policy's
    last layer and 1 on the value's (stable-baselines3, CleanRL; Andrychowicz et al. 2021);
    False: PyTorch's default initialisation (rsl_rl)."""
    clip_value_loss: bool = True
    """True: the clipped value loss of rsl_rl (value moves at most clip_param a step from the
    roll-out's V); False: the plain squared error (stable-baselines3's default)."""
    advantage_norm: str = "rollout"
    """advantages scaled to mean 0, std 1 over the whole roll-out ("rollout", rsl_rl 1.0.2) or
    over each mini-batch ("minibatch", stable-baselines3, CleanRL)."""
    adam_eps: float = 1e-8
    """Adam's epsilon (PyTorch's default, rsl_rl; stable-baselines3: 1e-5)."""
    seed: int = 0
    """seeds network initialisation and PPO's own generator (convention here)."""


# stable-baselines3's PPO where it differs from the defaults above (rsl_rl's, the paper lab's):
# PPOConfig(**SB3_STYLE, ...) reproduces it on the MuJoCo tasks of tests/bench_ppo.py
SB3_STYLE = dict(activation="tanh", orthogonal_init=True, clip_value_loss=False, advantage_norm="minibatch",
                 adam_eps=1e-5, obs_norm_eps=1e-8, obs_clip=10.0)


# settings an earlier version saved in its checkpoints, at the value this one always runs
RETIRED = {"num_std_groups": 1, "max_std": 0.0}


def config_from_dict(saved: dict) -> PPOConfig:
    """PPOConfig of a saved asdict() (lists back to tuples). A retired setting at the value
    this version runs is dropped; at any other value, ValueError naming it."""
    for name, value in saved.items():
        if name in RETIRED and value != RETIRED[name]:
            raise ValueError(f"ppo.{name}={value!r}: this version has no such setting (it runs "
                             f"{RETIRED[name]!r}); load it with the version that trained it")
    return PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()
                        if k not in RETIRED})


def check_ppo_config(cfg: PPOConfig) -> None:
    """Refuse a setting PPO cannot run with: ValueError naming the field, value and range."""
    widths_ok = lambda v: len(v) > 0 and all(isinstance(w, int) and w >= 1 for w in v)  # noqa: E731
    rules = [(name, lambda v: v >= 1, ">= 1") for name in ("num_steps", "num_epochs", "num_minibatches")]
    rules += [(name, lambda v: v > 0, "> 0") for name in ("learning_rate", "desired_kl", "lr_factor",
              "lr_min", "lr_max", "clip_param", "max_grad_norm", "init_std")]
    rules += [(name, lambda v: v >= 0, ">= 0") for name in ("value_coef", "entropy_coef", "obs_norm_eps")]
    rules += [("adam_eps", lambda v: v > 0, "> 0"),
              ("advantage_norm", lambda v: v in ("rollout", "minibatch"), "'rollout' or 'minibatch'")]
    rules += [("gamma", lambda v: 0 < v <= 1, "in (0, 1]"), ("lam", lambda v: 0 <= v <= 1, "in [0, 1]"),
              ("schedule", lambda v: v in ("adaptive", "fixed"), "'adaptive' or 'fixed'"),
              ("activation", lambda v: v in ACTIVATIONS, f"one of {sorted(ACTIVATIONS)}"),
              ("obs_clip", lambda v: v >= 0, ">= 0 (0: no clip)"),
              ("actor_hidden", widths_ok, "widths >= 1"), ("critic_hidden", widths_ok, "widths >= 1")]
    for name, ok, allowed in rules:
        if not ok(getattr(cfg, name)):
            raise ValueError(f"{name}={getattr(cfg, name)!r}: must be {allowed}")


class Act(NamedTuple):
    """What PPO.act returns for one step; all tensors detached."""
    actions: torch.Tensor    # (N, A) sampled a ~ pi(.|s)
    log_prob: torch.Tensor   # (N,)   log pi(a|s)
    value: torch.Tensor      # (N,)   V(s)
    mean: torch.Tensor       # (N, A) mu(s)
    std: torch.Tensor        # (N, A) sigma


# ---------------------------------------------------------------------------------------
# The math, as plain functions
# ---------------------------------------------------------------------------------------
def bootstrap_time_outs(rewards, values, time_outs, gamma: float):
    """Where an episode was cut by the time limit, not by failure, add the discounted value
    the cut removed. rsl_rl uses V(s_t) as a stand-in for V(s_{t+1}), whose observation
    the environment has already replaced by the reset one."""
    # r_t <- r_t + gamma V(s_t) [time-out at t]
    return rewards + gamma * values * time_outs.float()  # (T, N) or (N,)


def compute_gae(rewards, values, dones, last_values, gamma: float, lam: float):
    """Generalised advantage estimation (Schulman et al. 2016, Eq. 16), backwards in time.
    rewards, values, dones: (T, N); last_values: (N,) = V(s_T). dones[t] means the env was
    reset after step t, so nothing flows back across it. Returns (advantages, returns)."""
    T = rewards.shape[0]
    not_done = 1.0 - dones.float()  # (T, N)
    advantages = torch.zeros_like(rewards)  # (T, N)
    next_adv = torch.zeros_like(last_values)  # (N,)
    next_value = last_values  # (N,)
    for t in reversed(range(T)):
        # delta_t = r_t + gamma V(s_{t+1}) (1 - d_t) - V(s_t)
        delta = rewards[t] + gamma * next_value * not_done[t] - values[t]
        # A_t = delta_t + gamma lambda (1 - d_t) A_{t+1}
        next_adv = delta + gamma * lam * not_done[t] * next_adv
        advantages[t] = next_adv
        next_value = values[t]
    # R_t = A_t + V(s_t), the target of the value function
    return advantages, advantages + values


def normalize_advantages(advantages):
    """A_hat = (A - mean(A)) / (std(A) + 1e-8), over all the samples given."""
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)


def surrogate_loss(log_prob, old_log_prob, advantages, clip_param: float):
    """Negative clipped surrogate objective (PPO paper, Eq. 7), averaged over the batch."""
    # r_t(theta) = pi_theta(a|s) / pi_theta_old(a|s)
    ratio = torch.exp(log_prob - old_log_prob)  # (M,)
    # L^CLIP = E[min(r_t A_t, clip(r_t, 1 - eps, 1 + eps) A_t)]; we minimise -L^CLIP
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_param, 1.0 + clip_param) * advantages
    return -torch.min(unclipped, clipped).mean()


def value_loss(values, old_values, returns, clip_param: float, clipped: bool = True):
    """Clipped value loss (rsl_rl, after OpenAI baselines): the new value may not gain from
    moving more than clip_param away from the value seen during the roll-out. clipped=False:
    the plain E[(V - R)^2] (stable-baselines3)."""
    if not clipped:
        return (values - returns).pow(2).mean()
    # V_clip = V_old + clip(V - V_old, -eps, eps)
    v_clipped = old_values + (values - old_values).clamp(-clip_param, clip_param)  # (M,)
    # L^V = E[max((V - R)^2, (V_clip - R)^2)]
    return torch.max((values - returns).pow(2), (v_clipped - returns).pow(2)).mean()


def gaussian_kl(mu_old, sigma_old, mu_new, sigma_new):
    """KL(pi_old || pi_new) of diagonal Gaussians, summed over actions: (M, A) -> (M,)."""
    # KL = sum_a log(s_new / s_old) + (s_old^2 + (mu_old - mu_new)^2) / (2 s_new^2) - 1/2
    return (torch.log(sigma_new / sigma_old)
            + (sigma_old.pow(2) + (mu_old - mu_new).pow(2)) / (2.0 * sigma_new.pow(2))
            - 0.5).sum(-1)


def adaptive_lr(lr: float, kl: float, desired_kl: float, factor: float = 1.5,
                lr_min: float = 1e-5, lr_max: float = 1e-2) -> float:
    """rsl_rl's KL schedule: shrink lr when the policy moved too far, grow it when it barely
    moved, keep it inside [lr_min, lr_max]."""
    if kl > 2.0 * desired_kl:
        lr = lr / factor
    elif 0.0 < kl < 0.5 * desired_kl:  # kl = 0: first mini-batch, nothing moved yet
        lr = lr * factor
    return min(max(lr, lr_min), lr_max)


# ---------------------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------------------
ACTIVATIONS = {"elu": nn.ELU, "tanh": nn.Tanh}


def mlp(num_in: int, hidden: tuple, num_out: int, activation: str = "elu",
        orthogonal_gain: float = None) -> nn.Sequential:
    """Linear layers with an activation between them, none after the last (legged_gym).
    orthogonal_gain: orthogonal init, gain sqrt(2) inside and this on the last layer, biases 0."""
    layers, width = [], num_in
    for h in hidden:
        layers += [nn.Linear(width, h), ACTIVATIONS[activation]()]
        width = h
    layers.append(nn.Linear(width, num_out))
    if orthogonal_gain is not None:
        linears = [layer for layer in layers if isinstance(layer, nn.Linear)]
        for layer, gain in zip(linears, [math.sqrt(2)] * (len(linears) - 1) + [orthogonal_gain]):
            nn.init.orthogonal_(layer.weight, gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class ObsNormalizer(nn.Module):
    """Running mean and variance of raw observations over everything seen so far (all envs
    and steps pooled), merged batch by batch with Chan et al.'s parallel formula. Updated by
    PPO.act in train mode only."""

    def __init__(self, num_obs: int, eps: float = 1e-2, clip: float = 0.0):
        super().__init__()
        self.eps, self.clip = eps, clip
        self.register_buffer("mean", torch.zeros(num_obs))  # (O,)
        self.register_buffer("var", torch.ones(num_obs))  # (O,)
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """x: (n, O) raw observations."""
        if x.shape[0] == 0:
            return
        n = x.shape[0]
        batch_mean = x.mean(0)  # (O,)
        batch_var = x.var(0, unbiased=False)  # (O,)
        total = int(self.count) + n
        w = n / total  # share of the new batch in the pooled data
        delta = batch_mean - self.mean  # (O,)
        # mu <- mu + delta n / (c + n)
        self.mean += delta * w
        # var <- (c var + n var_b + delta^2 c n / (c + n)) / (c + n)
        self.var.copy_(self.var * (1.0 - w) + batch_var * w + delta.pow(2) * w * (1.0 - w))
        self.count.fill_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x_hat = (x - mu) / (sigma + eps), clipped to +-clip if clip > 0
        x_hat = (x - self.mean) / (torch.sqrt(self.var) + self.eps)
        return x_hat.clamp(-self.clip, self.clip) if self.clip > 0 else x_hat


class ActorCritic(nn.Module):
    """Diagonal Gaussian policy pi(a|s) = N(mu(s), diag(sigma^2)) with a learned,
    state-independent sigma, and a value function V(s). Both read normalised observations."""

    def __init__(self, num_obs: int, num_actions: int, cfg: PPOConfig):
        super().__init__()
        self.normalizer = ObsNormalizer(num_obs, cfg.obs_norm_eps, cfg.obs_clip) if cfg.normalize_obs \
            else nn.Identity()
        ortho = cfg.orthogonal_init
        self.actor = mlp(num_obs, tuple(cfg.actor_hidden), num_actions, cfg.activation, 0.01 if ortho else None)
        self.critic = mlp(num_obs, tuple(cfg.critic_hidden), 1, cfg.activation, 1.0 if ortho else None)
        self.log_std = nn.Parameter(torch.full((num_actions,), math.log(cfg.init_std)))  # (A,)

    def mean_std(self, obs_n: torch.Tensor):
        """obs_n: (n, O) normalised -> mu (n, A), sigma (n, A)."""
        mu = self.actor(obs_n)
        return mu, self.log_std.exp().expand_as(mu)

    def value(self, obs_n: torch.Tensor) -> torch.Tensor:
        return self.critic(obs_n).squeeze(-1)  # (n,)


def gaussian_log_prob(actions, mu, sigma):
    """log N(a; mu, sigma^2) summed over actions: (n, A) -> (n,)."""
    # log pi(a|s) = sum_a [-(a - mu)^2 / (2 sigma^2) - log sigma - log(2 pi) / 2]
    return (-(actions - mu).pow(2) / (2.0 * sigma.pow(2)) - torch.log(sigma)
            - 0.5 * math.log(2.0 * math.pi)).sum(-1)


def gaussian_entropy(sigma):
    """Entropy of the diagonal Gaussian, summed over actions: (n, A) -> (n,)."""
    # H = sum_a [1/2 + log(2 pi)/2 + log sigma]
    return (0.5 + 0.5 * math.log(2.0 * math.pi) + torch.log(sigma)).sum(-1)


# ---------------------------------------------------------------------------------------
# Roll-out storage
# ---------------------------------------------------------------------------------------
class RolloutStorage:
    """T steps x N envs of (normalised obs, action, reward, done, old log pi, old V, old mu,
    old sigma), then advantages and returns once the roll-out is finished."""

    def __init__(self, T: int, N: int, num_obs: int, num_actions: int, device):
        self.T, self.N = T, N
        z = lambda *shape: torch.zeros(*shape, device=device)  # noqa: E731
        self.obs = z(T, N, num_obs)  # (T, N, O), normalised
        self.actions = z(T, N, num_actions)  # (T, N, A)
        self.rewards = z(T, N)  # (T, N), time-out bootstrap included
        self.dones = torch.zeros(T, N, dtype=torch.bool, device=device)  # (T, N)
        self.log_prob = z(T, N)  # (T, N)
        self.values = z(T, N)  # (T, N)
        self.mean = z(T, N, num_actions)  # (T, N, A)
        self.std = z(T, N, num_actions)  # (T, N, A)
        self.advantages = z(T, N)  # (T, N)
        self.returns = z(T, N)  # (T, N)
        self.step = 0
        self.finished = False

    def clear(self):
        self.step, self.finished = 0, False


# ---------------------------------------------------------------------------------------
# PPO
# ---------------------------------------------------------------------------------------
class PPO:
    """One roll-out: T x (act, env step, store), finish_rollout(last_obs), update()."""

    def __init__(self, num_obs: int, num_actions: int, num_envs: int, cfg: PPOConfig,
                 device="cpu"):
        self.cfg, self.device = cfg, torch.device(device)
        self.num_obs, self.num_actions, self.num_envs = num_obs, num_actions, num_envs
        with torch.random.fork_rng(devices=[]):  # seed the init without touching global RNG
            torch.manual_seed(cfg.seed)
            self.actor_critic = ActorCritic(num_obs, num_actions, cfg).to(self.device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(cfg.seed)
        self.learning_rate = cfg.learning_rate
        self.optimizer = torch.optim.Adam(self.actor_critic.parameters(), lr=cfg.learning_rate,
                                          eps=cfg.adam_eps)
        self.storage = RolloutStorage(cfg.num_steps, num_envs, num_obs, num_actions, self.device)
        self.training = True

    # --- modes -------------------------------------------------------------------------
    def train_mode(self):
        """act() updates the observation normaliser."""
        self.training = True
        self.actor_critic.train()

    def eval_mode(self):
        """The normaliser stays as it is."""
        self.training = False
        self.actor_critic.eval()

    # --- roll-out ----------------------------------------------------------------------
    def _normalize(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor_critic.normalizer(obs.to(self.device, torch.float32))

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> Act:
        """obs: (N, O) raw. Samples a ~ N(mu(s), sigma^2) with PPO's own generator."""
        obs = obs.to(self.device, torch.float32)
        if self.training and isinstance(self.actor_critic.normalizer, ObsNormalizer):
            self.actor_critic.normalizer.update(obs)
        obs_n = self._normalize(obs)  # (N, O)
        mu, sigma = self.actor_critic.mean_std(obs_n)  # (N, A) each
        noise = torch.randn(mu.shape, generator=self.generator, device=self.device)
        # a = mu + sigma * xi,  xi ~ N(0, I)
        actions = mu + sigma * noise  # (N, A)
        return Act(actions, gaussian_log_prob(actions, mu, sigma),
                   self.actor_critic.value(obs_n), mu, sigma)

    @torch.no_grad()
    def store(self, obs, act: Act, rewards, dones, time_outs) -> None:
        """One step: obs (N, O) raw, as given to act(); rewards (N,); dones (N,) bool, true
        where the env was reset after this step (failure or time-out); time_outs (N,) bool,
        true where the reset came from the time limit."""
        s = self.storage
        if s.step >= s.T:
            raise RuntimeError("roll-out storage is full: call finish_rollout() and update()")
        t = s.step
        # normalised with the statistics act() has just used (nothing changed them since)
        s.obs[t] = self._normalize(obs)
        s.actions[t] = act.actions
        s.log_prob[t] = act.log_prob
        s.values[t] = act.value
        s.mean[t] = act.mean
        s.std[t] = act.std
        rewards = rewards.to(self.device, torch.float32).view(-1)  # (N,)
        time_outs = time_outs.to(self.device).view(-1).bool()  # (N,)
        s.rewards[t] = bootstrap_time_outs(rewards, act.value, time_outs, self.cfg.gamma)
        s.dones[t] = dones.to(self.device).view(-1).bool()
        s.step += 1

    @torch.no_grad()
    def finish_rollout(self, last_obs: torch.Tensor) -> None:
        """last_obs: (N, O) raw observation after the last step; its value V(s_T) closes
        the GAE recursion. Does not update the normaliser."""
        s = self.storage
        if s.step != s.T:
            raise RuntimeError(f"roll-out has {s.step} of {s.T} steps")
        last_values = self.actor_critic.value(self._normalize(last_obs))  # (N,)
        adv, s.returns = compute_gae(s.rewards, s.values, s.dones, last_values,
                                     self.cfg.gamma, self.cfg.lam)
        s.advantages = normalize_advantages(adv) if self.cfg.advantage_norm == "rollout" else adv
        s.finished = True

    # --- update ------------------------------------------------------------------------
    def update(self) -> dict:
        """num_epochs passes of num_minibatches random mini-batches over the roll-out, then
        clear the storage. Returns float metrics averaged over all mini-batches (the
        learning rate: its value after the last one)."""
        s, cfg = self.storage, self.cfg
        if not s.finished:
            raise RuntimeError("call finish_rollout(last_obs) before update()")
        batch, B = self._flat_batch(), s.T * s.N
        M = B // cfg.num_minibatches  # the B mod num_minibatches leftovers sit out an epoch
        sums = dict.fromkeys(("value", "surrogate", "entropy", "kl", "clip"), 0.0)
        for _ in range(cfg.num_epochs):
            order = torch.randperm(B, generator=self.generator, device=self.device)
            for k in range(cfg.num_minibatches):
                for key, value in self._minibatch_step(batch, order[k * M:(k + 1) * M]).items():
                    sums[key] += value
        s.clear()
        return self._summary({k: v / (cfg.num_epochs * cfg.num_minibatches) for k, v in sums.items()})

    def _flat_batch(self) -> dict:
        """The roll-out as (B, ...) tensors, B = T x N; sample t * N + n is env n's step t."""
        s = self.storage
        flat = lambda x: x.reshape(s.T * s.N, *x.shape[2:])  # noqa: E731  (T, N, ...) -> (B, ...)
        return {"obs": flat(s.obs), "actions": flat(s.actions), "old_lp": flat(s.log_prob),
                "old_v": flat(s.values), "old_mu": flat(s.mean), "old_sigma": flat(s.std),
                "adv": flat(s.advantages), "ret": flat(s.returns)}

    def _minibatch_step(self, b: dict, idx: torch.Tensor) -> dict:
        """One gradient step on the samples idx (M,) of batch b; its float statistics."""
        cfg = self.cfg
        mu, sigma = self.actor_critic.mean_std(b["obs"][idx])  # (M, A)
        log_prob = gaussian_log_prob(b["actions"][idx], mu, sigma)  # (M,)
        entropy = gaussian_entropy(sigma).mean()
        values = self.actor_critic.value(b["obs"][idx])  # (M,)
        with torch.no_grad():
            kl = gaussian_kl(b["old_mu"][idx], b["old_sigma"][idx], mu, sigma).mean().item()
            ratio = torch.exp(log_prob - b["old_lp"][idx])
            clip_frac = ((ratio - 1.0).abs() > cfg.clip_param).float().mean().item()
        if cfg.schedule == "adaptive":
            self.learning_rate = adaptive_lr(self.learning_rate, kl, cfg.desired_kl,
                                             cfg.lr_factor, cfg.lr_min, cfg.lr_max)
            for group in self.optimizer.param_groups:
                group["lr"] = self.learning_rate
        adv = b["adv"][idx]
        adv = normalize_advantages(adv) if cfg.advantage_norm == "minibatch" else adv
        l_surr = surrogate_loss(log_prob, b["old_lp"][idx], adv, cfg.clip_param)
        l_value = value_loss(values, b["old_v"][idx], b["ret"][idx], cfg.clip_param, cfg.clip_value_loss)
        # PPO Eq. 9, as a loss: L = -L^CLIP + c_1 L^V - c_2 H[pi]
        loss = l_surr + cfg.value_coef * l_value - cfg.entropy_coef * entropy
        self.optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.actor_critic.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        return {"value": l_value.item(), "surrogate": l_surr.item(), "entropy": entropy.item(),
                "kl": kl, "clip": clip_frac}

    def _summary(self, m: dict) -> dict:
        """update()'s metrics from the mini-batch means m."""
        return {
            "losses/value": m["value"],
            "losses/surrogate": m["surrogate"],
            "losses/entropy": m["entropy"],
            "policy/kl": m["kl"],
            "policy/learning_rate": float(self.learning_rate),
            "policy/std": self.actor_critic.log_std.detach().exp().mean().item(),
            "policy/clip_fraction": m["clip"],
        }

    # --- deployment and checkpoints ----------------------------------------------------
    @torch.no_grad()
    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """obs: (n, O) raw -> mean action mu(s): (n, A). Never updates the normaliser."""
        return self.actor_critic.actor(self._normalize(obs))

    def state_dict(self) -> dict:
        """Everything to resume exactly: networks and normaliser, optimiser, current
        learning rate, the generator. Roll-out storage is not included: save between
        update() and the next roll-out."""
        # deep copy: module and optimiser state dicts alias the live tensors, which the
        # next optimiser step would change under a checkpoint still held in memory
        return copy.deepcopy({
            "actor_critic": self.actor_critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "learning_rate": self.learning_rate,
            "generator": self.generator.get_state(),
        })

    def load_state_dict(self, d: dict) -> None:
        self.actor_critic.load_state_dict(d["actor_critic"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.learning_rate = float(d["learning_rate"])
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate
        self.generator.set_state(d["generator"].cpu())
        self.storage.clear()


class _DeployedActor(nn.Module):
    """Raw observation -> mean action, the normaliser inside."""

    def __init__(self, normalizer: nn.Module, actor: nn.Module):
        super().__init__()
        self.normalizer = normalizer
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.normalizer(obs))  # (n, O) -> (n, A)


def export_actor(ppo: PPO, path: str) -> None:
    """Write actor + normaliser as TorchScript (CPU, eval); load it with torch.jit.load
    alone, no project code needed, and call it on raw (n, O) observations."""
    ac = ppo.actor_critic
    module = _DeployedActor(copy.deepcopy(ac.normalizer), copy.deepcopy(ac.actor)).cpu().eval()
    module.requires_grad_(False)                 # inference: plain tensors out, no autograd graph
    torch.jit.script(module).save(path)


# ---------------------------------------------------------------------------------------
# Reading back: a training checkpoint {"iteration", "ppo": PPO.state_dict(), "config": the
# run's settings as a dict, ...}, or a shipped policy (export_actor's policy.pt with a
# policy.json beside it holding "iteration" and "config")
# ---------------------------------------------------------------------------------------
class CheckpointError(ValueError):
    """A file that is not a checkpoint or a shipped policy; one line, naming the file."""


def _first_line(err: Exception, width: int = 120) -> str:
    return f"{type(err).__name__}: {(str(err).splitlines() or [''])[0][:width]}"


def load_run(path, keys=("iteration", "ppo", "config")) -> dict:
    """A checkpoint's state, loaded with weights_only=True (no code runs from the file);
    CheckpointError naming it unless it is a dict holding `keys`."""
    if not Path(path).is_file():
        raise CheckpointError(f"no checkpoint at {path}; train first (`make train`)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:           # truncated, empty, random bytes, or not ours
        raise CheckpointError(f"{path}: not a readable checkpoint ({_first_line(err)})") from None
    if not isinstance(state, dict) or not set(keys) <= set(state):
        lacks = sorted(set(keys) - set(state if isinstance(state, dict) else ()))
        raise CheckpointError(f"{path}: not a multiamp checkpoint (it lacks {lacks})")
    return state


def agent_from(state: dict, num_obs: int, num_actions: int) -> PPO:
    """The PPO agent (policy, value, observation normaliser) of a load_run state, in
    evaluation mode; its settings are state["config"]["ppo"]."""
    try:
        agent = PPO(num_obs, num_actions, 1, config_from_dict(state["config"]["ppo"]))
    except (ValueError, TypeError, KeyError, AttributeError) as err:
        raise CheckpointError(f"checkpoint settings: {err}") from None
    try:
        agent.load_state_dict(state["ppo"])
    except (RuntimeError, KeyError) as err:      # another network's shapes, a foreign dict
        raise CheckpointError(f"checkpoint weights do not fit its settings ({_first_line(err)})") from None
    agent.eval_mode()
    return agent


def load_policy(path, num_obs: int, num_actions: int):
    """A checkpoint, or a shipped policy.pt (TorchScript) with its policy.json beside.
    -> (act: raw obs (n, O) -> mean actions (n, A), the run's settings, its iteration)"""
    path = Path(path)
    if path.name != "policy.pt":
        state = load_run(path)
        return agent_from(state, num_obs, num_actions).act_inference, state["config"], state["iteration"]
    about = path.with_name("policy.json")
    if not path.is_file() or not about.is_file():
        raise CheckpointError(f"{path}: a shipped policy needs policy.pt and policy.json")
    try:
        module, meta = torch.jit.load(str(path)), json.loads(about.read_text())
        config, iteration = meta["config"], meta["iteration"]
    except Exception as err:           # not TorchScript, not JSON, or lacking a key
        raise CheckpointError(f"{path}: not a shipped policy ({_first_line(err)})") from None
    return (lambda obs: module(obs.float()).detach()), config, iteration

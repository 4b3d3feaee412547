"""The style side of Multi-AMP: one least-squares discriminator per style, its input
normaliser, its own optimiser, its roll-out buffer, and the style reward.

Paper: Vollenweider et al., "Advanced Skills through Multiple Adversarial Motion Priors
in Reinforcement Learning" (arXiv:2203.14912).
  - Sec. II (before its subsections), Eq. 1: per style i a discriminator D^i scores descriptors
    d = [phi(s), phi(s')] with +1 on motion data M^i and -1 on the policy's roll-out
    buffer B^i (least squares), plus a gradient penalty w_gp/2 on motion-data samples.
  - Sec. II-A, Eq. 2: style reward r_style = -log(1 - sigmoid(D^i(d))), only the
    active style's D^i scores a step.
  - Sec. II-C, Algorithm 1 (line numbers as typeset: Require unnumbered, end-lines
    numbered; multiamp.py uses the same): lines 11-14 score each roll-out step with the
    active style's D^d, line 16 files it into B^d, lines 19-25 run n_updates passes, each
    taking K samples from M^d and K from B^d and one step on Eq. 1 for every style d.
  - Sec. II-D: a data-free style gets r_style = 0; here it has no discriminator, no
    buffer, no optimiser at all.

Two choices that differ from a public AMP implementation (AMP_for_hardware), on purpose:
  - each D^i has its OWN Adam, so PPO's adaptive learning-rate schedule never moves the
    discriminator's learning rate (there one Adam holds policy and discriminator);
  - the gradient penalty is taken with respect to the normalised descriptor, the very
    tensor the network sees (there it is taken w.r.t. raw data while the net sees
    normalised data), and the normaliser is fed RAW descriptors (there it is fed
    already-normalised ones).

Two options beyond the paper, off by default: Gaussian "instance noise" on the normalised
descriptors while D trains (DiscConfig.input_noise), which keeps D graded when the data
hold some columns still that a policy cannot (multiamp.py's presets use it); and that noise
adapted per style to hold each D's accuracy at a target (DiscConfig.adaptive_noise), the
balance between policy and discriminators that the paper's Remarks call vital.

Left out: the BCE loss of the original AMP, logit regularisation, several frames per
descriptor (always two), preloading M^i into a buffer (M^i arrives through a sampler),
reward scaling by dt (the caller owns the reward sum), how phi is computed (motion_data.py).

Imports: torch and the standard library only, so the file can be copied alone. Motion
data reaches it as a callable sampler(K) -> (phi_s, phi_s_next), never as a module.

Dimensions used in shape comments:
  N envs stepping at once        P phi dims (50 on our robot; any P works)
  K samples per update batch     C buffer capacity        n styles
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

Sampler = Callable[[int], "tuple[torch.Tensor, torch.Tensor]"]


@dataclass
class DiscConfig:
    """Settings of every style discriminator (all styles share them)."""

    hidden: tuple = (1024, 512)
    """Hidden layer widths (AMP_for_hardware), ReLU between (AMP_for_hardware: LeakyReLU),
    linear head."""
    learning_rate: float = 1e-3
    """Adam step size, held fixed. legged_gym / AMP_for_hardware start their shared Adam at
    1e-3 (that one then follows PPO's adaptive schedule; ours does not)."""
    weight_decay: float = 1e-3
    """L2 term on the hidden layers (Adam weight_decay). AMP_for_hardware (10e-4)."""
    head_weight_decay: float = 1e-1
    """L2 term on the linear head. AMP_for_hardware (10e-2)."""
    w_gp: float = 10.0
    """Gradient-penalty weight w_gp of Eq. 1 (the loss adds w_gp/2 E||grad D||^2).
    AMP_for_hardware uses 10 (paper gives no number)."""
    reward: str = "amp_log"
    """'amp_log': Eq. 2, -log(1 - sigmoid D) = softplus(D) (paper). 'lsgan': the original
    AMP reward max(0, 1 - 0.25 (D - 1)^2) (Peng et al. 2021, AMP_for_hardware)."""
    style_weight: float = 1.0
    """Multiplies r_style. Paper: r = r_task + r_style, no weight. (AMP_for_hardware: 2.)"""
    batch_size: int = 512
    """K of Algorithm 1, per source per update. Chosen here for CPU budgets;
    AMP_for_hardware uses one PPO minibatch (num_envs * 24 / 4)."""
    buffer_capacity: int = 100_000
    """Capacity C of each roll-out buffer B^i. AMP_for_hardware's AMPPPO default (1e5)."""
    n_updates: int = 20
    """n_updates of Algorithm 1. AMP_for_hardware: one per PPO minibatch, 5 epochs x 4."""
    normalizer_freeze_after: Optional[int] = None
    """Stop updating the normaliser once it has seen this many descriptors; None = never
    (AMP_for_hardware never freezes it)."""
    normalizer_clip: float = 10.0
    """Normalised inputs are clipped to +-this. AMP_for_hardware Normalizer (clip_obs 10)."""
    normalizer_eps: float = 1e-4
    """std = sqrt(var + eps). AMP_for_hardware Normalizer (epsilon 1e-4)."""
    input_noise: float = 0.0
    """Std of Gaussian "instance noise" added to the NORMALISED descriptors of both sources
    while D is trained (never when it scores the policy). 0: the paper. Noise blurs tiny
    differences a discriminator could otherwise separate perfectly (for example legs held
    still in the data against any exploration noise), so D stays graded instead of flat."""
    adaptive_noise: bool = False
    """True: each D's instance noise starts at input_noise and, after every update(), moves
    by noise_step towards holding that D's accuracy at noise_target (up when D tells the
    sources apart too well, down when it cannot), as adaptive discriminator augmentation
    does for GANs (Karras et al. 2020). False: input_noise throughout."""
    noise_target: float = 0.8
    """Accuracy the adaptive noise holds (chosen: with a fixed noise of 1.0 every D of the
    `paper_calm` run sat at 0.97-1.00 from iteration 50 on, its style reward nearly flat)."""
    noise_step: float = 0.05
    """Change of the adaptive noise per update() (chosen: 1.0 -> 3.0 in 40 iterations)."""
    noise_max: float = 10.0
    """Upper bound of the adaptive noise: the normalised inputs are clipped at +-10 anyway."""


def check_disc_config(cfg: DiscConfig) -> None:
    """Refuse a setting the discriminators cannot run with: ValueError naming field and range."""
    rules = [(name, lambda v: v >= 1, ">= 1") for name in ("batch_size", "buffer_capacity")]
    rules += [(name, lambda v: v > 0, "> 0") for name in ("learning_rate", "normalizer_clip",
                                                          "normalizer_eps")]
    rules += [(name, lambda v: v >= 0, ">= 0") for name in ("weight_decay", "head_weight_decay", "w_gp",
              "style_weight", "n_updates", "input_noise", "noise_step", "noise_max")]
    rules += [("noise_target", lambda v: 0.5 < v < 1.0, "in (0.5, 1): 0.5 is chance, 1 perfect")]
    rules += [("reward", lambda v: v in ("amp_log", "lsgan"), "'amp_log' or 'lsgan'"),
              ("hidden", lambda v: len(v) > 0 and all(isinstance(w, int) and w >= 1 for w in v),
               "widths >= 1"),
              ("normalizer_freeze_after", lambda v: v is None or v >= 1, "None or >= 1")]
    for name, ok, allowed in rules:
        if not ok(getattr(cfg, name)):
            raise ValueError(f"{name}={getattr(cfg, name)!r}: must be {allowed}")


# ---------------------------------------------------------------------------------------
# The math: plain functions.
# ---------------------------------------------------------------------------------------
def descriptor(phi: torch.Tensor, phi_next: torch.Tensor) -> torch.Tensor:
    # Sec. II-A: d_t = [phi(s_t), phi(s_t+1)]
    return torch.cat([phi, phi_next], dim=-1)  # (N, 2P)


def style_reward(logits: torch.Tensor, kind: str = "amp_log") -> torch.Tensor:
    """Style reward of discriminator outputs D, (N,) -> (N,). No weight applied."""
    if kind == "amp_log":
        # Eq. 2: r = -log(1 - sigmoid(D)) = -log(sigmoid(-D)) = log(1 + e^D) = softplus(D).
        # softplus never forms 1 - sigmoid(D), which rounds to 0 (log -> inf) for D > ~17 in float32.
        return F.softplus(logits)
    if kind == "lsgan":
        # AMP (Peng et al. 2021): r = max(0, 1 - 1/4 (D - 1)^2), 1 at D = +1, 0 at D <= -1
        return torch.clamp(1.0 - 0.25 * (logits - 1.0) ** 2, min=0.0)
    raise ValueError(f"unknown style reward {kind!r}; use 'amp_log' or 'lsgan'")


def gradient_penalty(disc: "StyleDiscriminator", d_norm: torch.Tensor) -> torch.Tensor:
    """E ||grad_d D(d)||^2 over a batch of NORMALISED descriptors d_norm, (K, 2P) -> ().

    The gradient is taken with respect to d_norm, the tensor the network's first layer
    sees, so the penalty constrains the function the network actually computes. A public
    AMP implementation differentiates with respect to raw data while feeding the net
    normalised data, which penalises a different (rescaled) gradient; we avoid that.
    """
    # enable_grad: the penalty needs a gradient even when evaluated under no_grad
    with torch.enable_grad():
        d_norm = d_norm.detach().requires_grad_(True)  # (K, 2P)
        logits = disc.logits(d_norm)  # (K,)
        # create_graph: the penalty itself must be differentiable w.r.t. the weights
        (grad,) = torch.autograd.grad(logits.sum(), d_norm, create_graph=True)  # (K, 2P)
        # Eq. 1, last term without w_gp/2: E_M[ ||grad_phi D^i(phi)||^2 ]
        return grad.pow(2).sum(dim=-1).mean()


def discriminator_loss(disc: "StyleDiscriminator", d_data: torch.Tensor,
                       d_policy: torch.Tensor, w_gp: float = 10.0, noise: float = 0.0
                       ) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 1 on RAW descriptors d_data ~ M^i, (K, 2P), and d_policy ~ B^i, (K, 2P);
    noise > 0 adds N(0, noise^2) to both after normalising (DiscConfig.input_noise).

    Returns the loss (differentiable w.r.t. disc's weights) and plain-float diagnostics:
    loss, grad_pen (E||grad D||^2, before the w_gp/2 factor), d_data and d_policy (mean D
    per source) and accuracy. The normaliser is read, not updated, here.
    """
    x_data = disc.normalize(d_data)  # (K, 2P)
    x_policy = disc.normalize(d_policy)  # (K, 2P)
    if noise > 0:  # instance noise, from torch's global generator (seeded by the caller)
        x_data = x_data + noise * torch.randn_like(x_data)
        x_policy = x_policy + noise * torch.randn_like(x_policy)
    D_data = disc.logits(x_data)  # (K,)
    D_policy = disc.logits(x_policy)  # (K,)
    grad_pen = gradient_penalty(disc, x_data)
    # Eq. 1: L^i = E_M[(D - 1)^2] + E_B[(D + 1)^2] + w_gp/2 E_M[||grad D||^2]
    # (AMP_for_hardware halves the first two terms and adds 10 E||grad||^2: a 4x larger
    # relative penalty than Eq. 1 with w_gp = 10. We follow the paper.)
    loss = ((D_data - 1.0) ** 2).mean() + ((D_policy + 1.0) ** 2).mean() + 0.5 * w_gp * grad_pen
    with torch.no_grad():
        # share of data scored > 0 and of policy scored < 0, averaged over the two sources
        accuracy = 0.5 * ((D_data > 0).float().mean() + (D_policy < 0).float().mean())
        diag = {"loss": loss.item(), "grad_pen": grad_pen.item(),
                "d_data": D_data.mean().item(), "d_policy": D_policy.mean().item(),
                "accuracy": accuracy.item()}
    return loss, diag


# ---------------------------------------------------------------------------------------
# Things that hold parameters or buffers.
# ---------------------------------------------------------------------------------------
class RunningNormalizer(nn.Module):
    """Running mean / variance of raw descriptors; normalise = clip((d - mean) / std).

    Statistics are merged batch by batch (Chan et al.'s parallel formula) in float64 and
    stored as module buffers, so they travel with the discriminator's state_dict.
    """

    def __init__(self, dim: int, eps: float, clip: float, freeze_after: Optional[int]):
        super().__init__()
        self.eps, self.clip, self.freeze_after = eps, clip, freeze_after
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))  # (2P,)
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))  # (2P,)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @property
    def frozen(self) -> bool:
        return self.freeze_after is not None and self.count.item() >= self.freeze_after

    @torch.no_grad()
    def update(self, d_raw: torch.Tensor) -> None:
        """Merge a batch of RAW descriptors (M, 2P) into the statistics (unless frozen)."""
        if self.frozen or d_raw.shape[0] == 0:
            return
        x = d_raw.to(torch.float64)  # (M, 2P)
        m = x.shape[0]
        batch_mean = x.mean(dim=0)  # (2P,)
        batch_var = x.var(dim=0, unbiased=False)  # (2P,)
        n = self.count
        total = n + m
        delta = batch_mean - self.mean
        # mean_ab = mean_a + delta m / (n + m)
        self.mean += delta * (m / total)
        # var_ab (n + m) = var_a n + var_b m + delta^2 n m / (n + m)
        self.var.copy_((self.var * n + batch_var * m + delta ** 2 * n * m / total) / total)
        self.count.copy_(total)

    def forward(self, d_raw: torch.Tensor) -> torch.Tensor:
        std = torch.sqrt(self.var + self.eps).to(d_raw.dtype)  # (2P,)
        x = (d_raw - self.mean.to(d_raw.dtype)) / std
        return torch.clamp(x, -self.clip, self.clip)  # (M, 2P)


class StyleDiscriminator(nn.Module):
    """One D^i: its normaliser and an MLP with a linear head. forward(d_raw) -> (B,)."""

    def __init__(self, phi_dim: int, cfg: DiscConfig):
        super().__init__()
        in_dim = 2 * phi_dim
        self.normalizer = RunningNormalizer(in_dim, cfg.normalizer_eps, cfg.normalizer_clip,
                                            cfg.normalizer_freeze_after)
        layers: list[nn.Module] = []
        for width in cfg.hidden:
            layers += [nn.Linear(in_dim, width), nn.ReLU()]
            in_dim = width
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(in_dim, 1)

    def normalize(self, d_raw: torch.Tensor) -> torch.Tensor:
        return self.normalizer(d_raw)  # (B, 2P)

    def logits(self, d_norm: torch.Tensor) -> torch.Tensor:
        """D on already-normalised descriptors, (B, 2P) -> (B,)."""
        return self.head(self.trunk(d_norm)).squeeze(-1)

    def forward(self, d_raw: torch.Tensor) -> torch.Tensor:
        return self.logits(self.normalize(d_raw))  # (B,)


class TransitionBuffer:
    """Roll-out buffer B^i: FIFO replay of the policy's descriptors, capacity C."""

    def __init__(self, capacity: int, dim: int, device="cpu"):
        self.capacity = capacity
        self.data = torch.zeros(capacity, dim, device=device)  # (C, 2P)
        self.next = 0  # row the next insert writes to
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def insert(self, d: torch.Tensor) -> None:
        """Append descriptors (M, 2P); the oldest are overwritten once C is reached."""
        d = d.detach().to(self.data.device, self.data.dtype)[-self.capacity:]  # (m, 2P)
        m = d.shape[0]
        if m == 0:
            return
        rows = (self.next + torch.arange(m, device=self.data.device)) % self.capacity
        self.data[rows] = d
        self.next = (self.next + m) % self.capacity
        self.size = min(self.size + m, self.capacity)

    def contents(self) -> torch.Tensor:
        """Everything stored, oldest first, (size, 2P)."""
        if self.size < self.capacity:
            return self.data[:self.size]
        return torch.cat([self.data[self.next:], self.data[:self.next]])

    def sample(self, k: int) -> torch.Tensor:
        """K rows drawn uniformly with replacement, (K, 2P); works for size < K too."""
        idx = torch.randint(0, self.size, (k,), device=self.data.device)
        return self.data[idx]


class MultiStyleDiscriminators:
    """All n styles: {D^i, B^i, M^i} for every style with data; nothing for data-free ones.

    styles are indexed 0..n-1 in the order of style_names (the one-hot selector's order).
    """

    def __init__(self, style_names: list[str], samplers: list[Optional[Sampler]],
                 phi_dim: int, cfg: DiscConfig, device="cpu"):
        assert len(style_names) == len(samplers), "one sampler (or None) per style"
        self.names, self.samplers, self.cfg, self.device = list(style_names), list(samplers), cfg, device
        self.phi_dim = phi_dim
        # Sec. II-D: an empty M^i makes style i data-free (r_style = 0, no D^i).
        self.has_data = [s is not None for s in samplers]
        self.discs: list[Optional[StyleDiscriminator]] = []
        self.optimizers: list[Optional[torch.optim.Optimizer]] = []
        self.buffers: list[Optional[TransitionBuffer]] = []
        for has in self.has_data:
            disc = opt = buf = None
            if has:
                disc = StyleDiscriminator(phi_dim, cfg).to(device)
                # Its own Adam: PPO's learning-rate schedule cannot reach it (see docstring).
                opt = torch.optim.Adam([
                    {"params": disc.trunk.parameters(), "weight_decay": cfg.weight_decay},
                    {"params": disc.head.parameters(), "weight_decay": cfg.head_weight_decay},
                ], lr=cfg.learning_rate)
                buf = TransitionBuffer(cfg.buffer_capacity, 2 * phi_dim, device)
            self.discs.append(disc)
            self.optimizers.append(opt)
            self.buffers.append(buf)
        self.noise = [cfg.input_noise] * len(style_names)  # each D's instance noise, now

    def _rows(self, i: int, style: torch.Tensor, switched: torch.Tensor) -> torch.Tensor:
        # steps that belong to style i; a switch step spans two styles and belongs to none
        return (style == i) & ~switched  # (N,) bool

    @torch.no_grad()
    def reward(self, phi: torch.Tensor, phi_next: torch.Tensor, style: torch.Tensor,
               switched: torch.Tensor) -> torch.Tensor:
        """Algorithm 1, lines 11-14: style_weight * r_style of every step, (N,).

        phi, phi_next: (N, P); style: (N,) long; switched: (N,) bool. Zero for data-free
        styles and for switch steps. The normalisers are only read, never updated, here.
        """
        d = descriptor(phi, phi_next).to(self.device)  # (N, 2P)
        style, switched = style.to(self.device), switched.to(self.device)
        r = torch.zeros(d.shape[0], device=self.device)  # (N,)
        for i, disc in enumerate(self.discs):
            rows = self._rows(i, style, switched)
            if disc is None or not rows.any():
                continue
            # Eq. 2 with the active style's D^i only
            r[rows] = self.cfg.style_weight * style_reward(disc(d[rows]), self.cfg.reward)
        return r

    @torch.no_grad()
    def store(self, phi: torch.Tensor, phi_next: torch.Tensor, style: torch.Tensor,
              switched: torch.Tensor) -> None:
        """Algorithm 1, line 16: file each step's descriptor into its style's B^i.

        Data-free styles have no buffer, switch steps are not filed.
        """
        d = descriptor(phi, phi_next).to(self.device)  # (N, 2P)
        style, switched = style.to(self.device), switched.to(self.device)
        for i, buf in enumerate(self.buffers):
            if buf is not None:
                buf.insert(d[self._rows(i, style, switched)])

    def update(self) -> dict[str, float]:
        """Algorithm 1, lines 19-25: n_updates passes; each updates every D^d once.

        A style is skipped when it is data-free or its B^d is still empty. Returns the
        mean over passes of each updated style's diagnostics, keyed
        disc/<name>/{loss,grad_pen,d_data,d_policy,accuracy} and style/<name>/reward
        (the weighted style reward the current D^d gives the policy batch b^pi).
        """
        cfg, K = self.cfg, self.cfg.batch_size
        sums: dict[str, float] = {}
        for _ in range(cfg.n_updates):
            for i, (disc, opt, buf) in enumerate(zip(self.discs, self.optimizers, self.buffers)):
                if disc is None or len(buf) == 0:
                    continue
                # b^M: K transitions of M^d, b^pi: K transitions of B^d
                phi_s, phi_s_next = self.samplers[i](K)  # (K, P) each
                d_data = descriptor(phi_s, phi_s_next).to(self.device, torch.float32)  # (K, 2P)
                d_policy = buf.sample(K)  # (K, 2P)
                # the normaliser learns from RAW descriptors of both sources, before the
                # step, so the very first step already sees sensibly scaled inputs
                disc.normalizer.update(torch.cat([d_data, d_policy]))  # (2K, 2P)
                # update D^d according to Eq. 1
                loss, diag = discriminator_loss(disc, d_data, d_policy, cfg.w_gp, self.noise[i])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                name = self.names[i]
                for key, value in diag.items():
                    sums[f"disc/{name}/{key}"] = sums.get(f"disc/{name}/{key}", 0.0) + value
                with torch.no_grad():
                    r = cfg.style_weight * style_reward(disc(d_policy), cfg.reward).mean().item()
                sums[f"style/{name}/reward"] = sums.get(f"style/{name}/reward", 0.0) + r
        out = {key: value / cfg.n_updates for key, value in sums.items()}
        if cfg.adaptive_noise:
            out.update(self.adapt_noise(out))
        return out

    def adapt_noise(self, diag: dict[str, float]) -> dict[str, float]:
        """After an update: each D's noise one noise_step up if its mean accuracy of the
        passes was above noise_target, one down if below, inside [0, noise_max]. Returns
        disc/<name>/noise, the noise the next update will use."""
        cfg, out = self.cfg, {}
        for i, name in enumerate(self.names):
            accuracy = diag.get(f"disc/{name}/accuracy")
            if accuracy is None:                     # data-free, or its buffer still empty
                continue
            step = cfg.noise_step * ((accuracy > cfg.noise_target) - (accuracy < cfg.noise_target))
            self.noise[i] = min(max(self.noise[i] + step, 0.0), cfg.noise_max)
            out[f"disc/{name}/noise"] = self.noise[i]
        return out

    def num_parameters(self) -> int:
        return sum(p.numel() for disc in self.discs if disc is not None for p in disc.parameters())

    def state_dict(self) -> dict:
        """Nets (with their normalisers), optimisers, and the buffers' full contents and
        write position. Data-free styles have nothing to save."""
        styles = {}
        for name, disc, opt, buf in zip(self.names, self.discs, self.optimizers, self.buffers):
            if disc is None:
                continue
            # the buffer's storage as laid out (not reordered), so sampling row indices
            # after a reload picks the same rows as before it
            styles[name] = {"disc": disc.state_dict(), "optimizer": opt.state_dict(),
                            "buffer": buf.data[:buf.size].clone(), "buffer_next": buf.next}
        return {"names": list(self.names), "has_data": list(self.has_data), "styles": styles,
                "noise": list(self.noise)}

    def load_state_dict(self, state: dict) -> None:
        assert state["names"] == self.names and state["has_data"] == self.has_data, \
            "checkpoint was written for other styles"
        self.noise = list(state.get("noise", self.noise))   # older checkpoints: input_noise
        for name, disc, opt, buf in zip(self.names, self.discs, self.optimizers, self.buffers):
            if disc is None:
                continue
            s = state["styles"][name]
            disc.load_state_dict(s["disc"])
            opt.load_state_dict(s["optimizer"])
            rows = s["buffer"]  # (size, 2P)
            assert rows.shape[0] <= buf.capacity, "checkpoint buffer exceeds this capacity"
            buf.data[:rows.shape[0]] = rows.to(buf.data.device)
            buf.size, buf.next = rows.shape[0], s["buffer_next"]

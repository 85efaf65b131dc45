"""Soft actor-critic with a shared observation embedder trained by the Q1 loss only.

The paper's scheme (Karstensen et al. 2023): one embedder (LSTM, feedforward or none) feeds
Q1, Q2 and the policy. Per update its output ``z`` is computed once; Q1 gets ``z`` with its
gradient, Q2 and the policy get ``z.detach()``, and only the Q1 optimiser holds the
embedder's parameters. A target embedder is Polyak-averaged with the target critics.

Everything else is standard SAC: twin Q networks and targets (tau), a learned temperature
with target entropy -|A|, a tanh-squashed Gaussian policy with log-std in [-20, 2], and
``tanh(mean)`` for evaluation. Losses are averaged over the replay batch's mask, so padded and
burn-in steps contribute nothing. No bootstrap through a terminal step; truncated episodes
bootstrap from their final observation.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from .networks import Embedder, QNetwork, SquashedGaussianPolicy, make_embedder, space_size


class ActorModel(nn.Module):
    """What an exploration worker or an evaluator needs: the embedder and the policy.

    ``cfg``: the run's :class:`~endoarch.rl.config.TrainConfig` (its embedder, embed_dim and
    hidden); the input and output sizes are those of the environment's spaces."""

    def __init__(self, cfg, observation_space, action_space):
        super().__init__()
        obs_dim = space_size(observation_space, "observation_space")
        act_dim = space_size(action_space, "action_space")
        self.embedder: Embedder = make_embedder(cfg.embedder, obs_dim, cfg.embed_dim)
        self.policy = SquashedGaussianPolicy(self.embedder.out_dim, act_dim, list(cfg.hidden))

    @classmethod
    def for_env(cls, cfg, env) -> "ActorModel":
        return cls(cfg, env.observation_space, env.action_space)

    @torch.no_grad()
    def act(self, obs: np.ndarray, state, deterministic: bool):
        """One step for one observation: (action (A,), new recurrent state)."""
        x = torch.as_tensor(np.asarray(obs, np.float32)).view(1, 1, -1)
        z, state = self.embedder.forward_seq(x, state)
        a, _ = self.policy(z[:, 0], deterministic=deterministic, with_log_prob=False)
        return a[0].numpy().astype(np.float32), state


class SAC:
    """The learner. ``cfg``: the run's :class:`~endoarch.rl.config.TrainConfig` (the network and
    SAC fields are read from it); the spaces: the environment's; ``device``: None = cfg.device."""

    def __init__(self, cfg, observation_space, action_space, device: str | None = None):
        self.cfg = cfg
        self.device = torch.device(cfg.device if device is None else device)
        self.actor = ActorModel(cfg, observation_space, action_space).to(self.device)
        self.embedder = self.actor.embedder
        self.policy = self.actor.policy
        zd = self.embedder.out_dim
        act_dim = space_size(action_space, "action_space")
        self.q1 = QNetwork(zd, act_dim, list(cfg.hidden)).to(self.device)
        self.q2 = QNetwork(zd, act_dim, list(cfg.hidden)).to(self.device)
        self.q1_target = copy.deepcopy(self.q1).requires_grad_(False)
        self.q2_target = copy.deepcopy(self.q2).requires_grad_(False)
        self.embedder_target = copy.deepcopy(self.embedder).requires_grad_(False)
        self.log_alpha = torch.tensor(float(np.log(cfg.init_temperature)), device=self.device, requires_grad=True)

        # Gradient routing: the embedder's parameters are in the Q1 optimiser and nowhere else.
        q1_groups = [{"params": list(self.q1.parameters()), "lr": cfg.lr}]
        emb_params = list(self.embedder.parameters())
        if emb_params:
            q1_groups.append({"params": emb_params, "lr": cfg.embedder_lr or cfg.lr})
        self.q1_opt = torch.optim.Adam(q1_groups)
        self.q2_opt = torch.optim.Adam(self.q2.parameters(), lr=cfg.lr)
        self.policy_opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.optimizers = {"q1": self.q1_opt, "q2": self.q2_opt, "policy": self.policy_opt,
                           "alpha": self.alpha_opt}
        self._base_lrs = {k: [g["lr"] for g in o.param_groups] for k, o in self.optimizers.items()}
        self.updates = 0

    @property
    def alpha(self) -> float:
        return self.log_alpha.exp().item()

    def set_lr_factor(self, factor: float) -> None:
        """Scale every learning rate (linear decay schedule driven by the trainer)."""
        for k, opt in self.optimizers.items():
            for g, base in zip(opt.param_groups, self._base_lrs[k]):
                g["lr"] = base * factor

    # ------------------------------------------------------------------ the update
    def _step(self, opts: list, loss: torch.Tensor) -> None:
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        for opt in opts:
            if self.cfg.grad_clip > 0:
                params = [p for g in opt.param_groups for p in g["params"]]
                nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
            opt.step()

    def update(self, batch: dict[str, np.ndarray], losses: tuple[str, ...] = ("q1", "q2", "policy", "alpha")) -> dict[str, float]:
        """One gradient update on a replay batch. ``losses`` selects which optimisers step
        (all four normally; the routing tests drive them one at a time)."""
        dev = self.device
        obs = torch.as_tensor(batch["obs"], device=dev)          # (B, L+1, D)
        mask = torch.as_tensor(batch["mask"], device=dev)        # (B, L)
        # The embedder runs over whole sequences (burn-in and padding included, so the recurrent
        # state is right); the heads only see the loss steps: padded and burn-in steps are
        # dropped here and contribute nothing to any loss.
        loss_steps = mask.nonzero(as_tuple=True)
        act = torch.as_tensor(batch["actions"], device=dev)[loss_steps]
        rew = torch.as_tensor(batch["rewards"], device=dev)[loss_steps] * self.cfg.reward_scale
        done = torch.as_tensor(batch["done"], device=dev)[loss_steps]

        z_all, _ = self.embedder.forward_seq(obs)                # gradient -> embedder via Q1 only
        z = z_all[:, :-1][loss_steps]
        z_next = z_all[:, 1:][loss_steps].detach()
        zd = z.detach()
        alpha = self.log_alpha.exp().detach()

        with torch.no_grad():
            zt_all, _ = self.embedder_target.forward_seq(obs)
            a_next, logp_next = self.policy(z_next)
            zt_next = zt_all[:, 1:][loss_steps]
            q_next = torch.min(self.q1_target(zt_next, a_next), self.q2_target(zt_next, a_next))
            y = rew + self.cfg.gamma * (1.0 - done) * (q_next - alpha * logp_next)
            clipped = None
            if self.cfg.q_target_range is not None:
                lo, hi = self.cfg.q_target_range
                clipped = ((y < lo) | (y > hi)).float().mean().item()  # whether the bounds act at all
                y = y.clamp(lo, hi)

        out = {}
        # Critics: one backward of the sum (their parameters are disjoint: Q1 + embedder, Q2),
        # then each optimiser clips and steps its own parameters.
        critic_loss, critic_opts = 0.0, []
        if "q1" in losses:
            q1_loss = torch.mean((self.q1(z, act) - y) ** 2)
            critic_loss, out["q1_loss"] = critic_loss + q1_loss, q1_loss.item()
            critic_opts.append(self.q1_opt)
        if "q2" in losses:
            q2_loss = torch.mean((self.q2(zd, act) - y) ** 2)
            critic_loss, out["q2_loss"] = critic_loss + q2_loss, q2_loss.item()
            critic_opts.append(self.q2_opt)
        if critic_opts:
            self._step(critic_opts, critic_loss)
        if "policy" in losses or "alpha" in losses:
            a_new, logp = self.policy(zd)
            if "policy" in losses:
                # The critics only pass gradients through to the action: freezing their
                # parameters skips their weight gradients (a third of the backward pass).
                self.q1.requires_grad_(False)
                self.q2.requires_grad_(False)
                q_new = torch.min(self.q1(zd, a_new), self.q2(zd, a_new))
                policy_loss = torch.mean(alpha * logp - q_new)
                self._step([self.policy_opt], policy_loss)
                self.q1.requires_grad_(True)
                self.q2.requires_grad_(True)
                out["policy_loss"] = policy_loss.item()
            if "alpha" in losses:
                alpha_loss = -torch.mean(self.log_alpha * (logp.detach() + self.cfg.target_entropy))
                self._step([self.alpha_opt], alpha_loss)
            out["entropy"] = -torch.mean(logp.detach()).item()
        self._polyak()
        self.updates += 1
        out["alpha"] = self.alpha
        out["q_mean"] = torch.mean(y).item()
        if clipped is not None:
            out["q_target_clipped"] = clipped
        return out

    @torch.no_grad()
    def _polyak(self) -> None:
        tau = self.cfg.tau
        for src, dst in ((self.q1, self.q1_target), (self.q2, self.q2_target),
                         (self.embedder, self.embedder_target)):
            for p, pt in zip(src.parameters(), dst.parameters()):
                pt.mul_(1.0 - tau).add_(p, alpha=tau)

    # ------------------------------------------------------------------ weights / state
    def actor_weights(self) -> dict[str, np.ndarray]:
        """The embedder + policy weights as numpy arrays (cheap to pickle to workers)."""
        return {k: v.detach().cpu().numpy().copy() for k, v in self.actor.state_dict().items()}

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "q1": self.q1.state_dict(), "q2": self.q2.state_dict(),
                "q1_target": self.q1_target.state_dict(), "q2_target": self.q2_target.state_dict(),
                "embedder_target": self.embedder_target.state_dict(),
                "log_alpha": self.log_alpha.detach().clone(),
                "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
                "updates": self.updates}

    def load_state_dict(self, d: dict) -> None:
        self.actor.load_state_dict(d["actor"])
        for k in ("q1", "q2", "q1_target", "q2_target", "embedder_target"):
            getattr(self, k).load_state_dict(d[k])
        with torch.no_grad():
            self.log_alpha.copy_(d["log_alpha"])
        for k, o in self.optimizers.items():
            o.load_state_dict(d["optimizers"][k])
        self.updates = int(d["updates"])


def load_actor_weights(actor: ActorModel, weights: dict[str, np.ndarray]) -> None:
    actor.load_state_dict({k: torch.as_tensor(v) for k, v in weights.items()})


class Policy:
    """A deterministic (tanh(mean)) or stochastic controller with its recurrent state:
    ``reset()`` at each episode start, then ``act(obs) -> action``."""

    def __init__(self, actor: ActorModel, deterministic: bool = True):
        self.actor = actor.eval()
        self.deterministic = deterministic
        self.state = None

    def reset(self) -> None:
        self.state = None

    def act(self, obs) -> np.ndarray:
        a, self.state = self.actor.act(obs, self.state, self.deterministic)
        return a

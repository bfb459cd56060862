"""MuZero's categorical value/reward representation.

A scalar x is squashed by h(x) = sign(x)(sqrt(|x|+1)-1) + eps*x (invertible), clipped, and spread over
the two neighbouring bins of a linear support ("two-hot"); the expectation of a distribution over the
bins, mapped back by h^-1, is the scalar again::

    sup = Support(cfg.value_support)
    target = sup.scalar_to_probs(z)             # [B, bins], for the cross-entropy
    value = sup.logits_to_scalar(value_logits)  # [B], for search and priorities
"""

from __future__ import annotations

import torch

from .config import SupportConfig


def transform(x: torch.Tensor, eps: float) -> torch.Tensor:
    """h(x) = sign(x)(sqrt(|x|+1)-1) + eps*x."""
    return torch.sign(x) * (torch.sqrt(x.abs() + 1) - 1) + eps * x


def inverse_transform(y: torch.Tensor, eps: float) -> torch.Tensor:
    """h^-1(y), closed form (MuZero appendix F)."""
    if eps == 0:
        return torch.sign(y) * ((y.abs() + 1) ** 2 - 1)
    inner = (torch.sqrt(1 + 4 * eps * (y.abs() + 1 + eps)) - 1) / (2 * eps)
    return torch.sign(y) * (inner**2 - 1)


class Support:
    """Two-hot encoding over ``bins`` linear points in transformed space."""

    def __init__(self, cfg: SupportConfig) -> None:
        self.cfg = cfg
        self.bins = cfg.bins
        self.eps = cfg.eps
        self.limit = float(transform(torch.tensor(cfg.max_value, dtype=torch.float64), cfg.eps))
        self.step = 2 * self.limit / (cfg.bins - 1)

    def points(self, device: torch.device | str = "cpu") -> torch.Tensor:
        return torch.linspace(-self.limit, self.limit, self.bins, device=device)

    def scalar_to_probs(self, x: torch.Tensor) -> torch.Tensor:
        """[...] scalars -> [..., bins] two-hot probabilities (values beyond max_value are clipped)."""
        y = transform(x.double(), self.eps).clamp(-self.limit, self.limit)
        pos = (y + self.limit) / self.step
        low = pos.floor().clamp(0, self.bins - 1)
        frac = pos - low
        high = (low + 1).clamp(max=self.bins - 1)
        probs = torch.zeros(*x.shape, self.bins, dtype=torch.float64, device=x.device)
        probs.scatter_add_(-1, low.long().unsqueeze(-1), (1 - frac).unsqueeze(-1))
        probs.scatter_add_(-1, high.long().unsqueeze(-1), frac.unsqueeze(-1))
        return probs.to(x.dtype if x.is_floating_point() else torch.float32)

    def probs_to_scalar(self, probs: torch.Tensor) -> torch.Tensor:
        """[..., bins] probabilities -> [...] scalars."""
        y = (probs.double() * self.points(probs.device).double()).sum(-1)
        return inverse_transform(y, self.eps).to(probs.dtype)

    def translate_logits(self, logits: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """[B, bins] logits, [B] shifts in transformed units -> the log-probabilities of the distribution moved
        by ``delta`` along the support: each bin's mass two-hot onto its shifted point, so the mean in
        transformed space moves by exactly ``delta`` (mass pushed past an end stays in the end bin).
        Differentiable in both (through the two-hot fraction)."""
        probs = torch.softmax(logits, dim=-1)
        pos = delta / self.step
        whole = pos.detach().floor()
        frac = (pos - whole).unsqueeze(-1)
        idx = torch.arange(self.bins, device=logits.device) + whole.long().unsqueeze(-1)
        low, high = idx.clamp(0, self.bins - 1), (idx + 1).clamp(0, self.bins - 1)
        out = torch.zeros_like(probs).scatter_add(-1, low, probs * (1 - frac)).scatter_add(-1, high, probs * frac)
        return out.clamp_min(1e-12).log()

    def logits_to_scalar(self, logits: torch.Tensor) -> torch.Tensor:
        return self.probs_to_scalar(torch.softmax(logits, dim=-1))

    def __repr__(self) -> str:
        return f"Support(bins={self.bins}, max_value={self.cfg.max_value}, limit={self.limit:.4f})"

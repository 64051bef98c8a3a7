"""Q-networks (paper Fig. 3): 2 hidden layers of 64, plain or dueling (V + A - mean A), optionally with LayerNorm (PQN)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from app.domain.algorithms.policy import NetworkPolicy
from app.domain.fields.base import Bounds


class QNetwork(nn.Module):
    """Position (2,) normalised to [-1, 1], and on time-varying fields the normalised time (``n_inputs`` 3) -> 16 Q-values."""

    def __init__(
        self, n_actions: int = 16, hidden: int = 64, n_hidden: int = 2, dueling: bool = False, n_inputs: int = 2, layer_norm: bool = False
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = n_inputs
        for _ in range(n_hidden):
            layers += [nn.Linear(width, hidden), *([nn.LayerNorm(hidden)] if layer_norm else []), nn.ReLU()]
            width = hidden
        self.dueling = dueling
        if dueling:
            self.body = nn.Sequential(*layers)
            self.value = nn.Linear(width, 1)
            self.advantage = nn.Linear(width, n_actions)
        else:
            self.body = nn.Sequential(*layers, nn.Linear(width, n_actions))

    def advantages(self, obs: torch.Tensor) -> torch.Tensor:
        """The dueling head's centred advantages ``A - mean(A)`` (zero mean per state)."""
        a = self.advantage(self.body(obs))
        return a - a.mean(dim=1, keepdim=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.dueling:
            return self.body(obs)  # type: ignore[no-any-return]
        h = self.body(obs)
        a = self.advantage(h)
        return self.value(h) + a - a.mean(dim=1, keepdim=True)  # type: ignore[no-any-return]

    def to_policy(self, bounds: Bounds, meta: dict[str, object]) -> NetworkPolicy:
        """Export the weights to the NumPy policy (see ``policy`` for the file format)."""

        def arr(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().double().numpy().copy()

        linears = [m for m in self.body if isinstance(m, nn.Linear)]
        layers = [(arr(m.weight), arr(m.bias)) for m in linears]
        norms = [(arr(m.weight), arr(m.bias)) for m in self.body if isinstance(m, nn.LayerNorm)]
        head = {}
        if self.dueling:
            head = {
                "wv": arr(self.value.weight),
                "bv": arr(self.value.bias),
                "wa": arr(self.advantage.weight),
                "ba": arr(self.advantage.bias),
            }
        return NetworkPolicy(layers, bounds, self.dueling, head, dict(meta), norms)

"""The two rewards of SPEC section 1; the arithmetic lives in ``kernels.env_step``."""

from __future__ import annotations

from app.domain.errors import Choice
from app.domain.navigation import kernels


class Reward(Choice):
    """``energy``: the paper's eqs. 1-4 (minus the step's effort); ``lan``: Lan et al.'s baseline."""

    ENERGY = "energy"
    LAN = "lan"

    @property
    def kernel_code(self) -> int:
        return kernels.REWARD_ENERGY if self is Reward.ENERGY else kernels.REWARD_LAN

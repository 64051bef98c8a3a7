"""The two rewards of SPEC section 1; the arithmetic lives in ``kernels.env_step``."""

from __future__ import annotations

from enum import StrEnum

from app.domain.errors import InvalidInput
from app.domain.navigation import kernels


class Reward(StrEnum):
    """``energy``: the paper's eqs. 1-4 (minus the step's effort); ``lan``: Lan et al.'s baseline."""

    ENERGY = "energy"
    LAN = "lan"

    @property
    def kernel_code(self) -> int:
        return kernels.REWARD_ENERGY if self is Reward.ENERGY else kernels.REWARD_LAN

    @classmethod
    def parse(cls, value: str) -> Reward:
        try:
            return cls(value)
        except ValueError:
            raise InvalidInput("reward", f"unknown reward {value!r}; choose one of energy, lan") from None

"""Gymnasium environments of the Furuta pendulum rig, one per file."""

from .base import FurutaEnv, default_config
from .furuta_balance_v0 import FurutaBalanceEnv
from .furuta_balance_v1 import FurutaBalanceV1Env
from .furuta_real_v0 import FurutaRealEnv
from .furuta_v0 import FurutaSwingUpEnv
from .furuta_v1 import FurutaSwingUpV1Env

__all__ = [
    "FurutaEnv",
    "FurutaSwingUpEnv",
    "FurutaBalanceEnv",
    "FurutaSwingUpV1Env",
    "FurutaBalanceV1Env",
    "FurutaRealEnv",
    "default_config",
]

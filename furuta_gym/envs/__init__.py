"""Gymnasium environments of the Furuta pendulum rig, one per file."""

from .base import FurutaEnv, default_config
from .furuta_balance_v0 import FurutaBalanceEnv
from .furuta_real_v0 import FurutaRealEnv
from .furuta_v0 import FurutaSwingUpEnv

__all__ = ["FurutaEnv", "FurutaSwingUpEnv", "FurutaBalanceEnv", "FurutaRealEnv", "default_config"]

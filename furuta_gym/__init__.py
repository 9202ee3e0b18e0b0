"""furuta-gym: a MuJoCo simulator and Gymnasium environments of a rotary inverted (Furuta) pendulum rig."""

from gymnasium.envs.registration import register, registry

from .model import build_model
from .params import FurutaParams, as_params

__version__ = "0.1.0"

ENV_IDS = {"Furuta-v0": "furuta_gym.envs:FurutaSwingUpEnv", "FurutaBalance-v0": "furuta_gym.envs:FurutaBalanceEnv"}
for _env_id, _entry_point in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point)

__all__ = ["FurutaParams", "as_params", "build_model", "ENV_IDS"]

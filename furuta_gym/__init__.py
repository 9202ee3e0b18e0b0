from .params import FurutaParams, as_params
from .model import build_model

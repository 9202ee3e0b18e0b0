"""System identification: rig logs -> calibrated FurutaParams (see `fit.identify`)."""

from .closedloop import balance_log
from .fit import NAMES, Estimate, Identification, fit_quality, identify, least_squares_fit, output_error_fit
from .logs import Log, check_log, load_log
from .pem import kstep_fit, prediction_error_fit
from .split import params_from_constants

__all__ = [
    "NAMES",
    "Estimate",
    "Identification",
    "Log",
    "balance_log",
    "check_log",
    "fit_quality",
    "identify",
    "kstep_fit",
    "least_squares_fit",
    "load_log",
    "output_error_fit",
    "params_from_constants",
    "prediction_error_fit",
]

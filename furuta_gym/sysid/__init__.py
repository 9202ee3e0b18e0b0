"""System identification: rig logs -> calibrated FurutaParams (see `fit.identify`)."""

from .fit import NAMES, Estimate, Identification, fit_quality, identify, least_squares_fit, output_error_fit
from .logs import Log, check_log, load_log
from .split import params_from_constants

__all__ = ["NAMES", "Estimate", "Identification", "Log", "check_log", "fit_quality", "identify",
           "least_squares_fit", "load_log", "output_error_fit", "params_from_constants"]

"""System identification: fit a robot's model parameters to its recordings (:func:`fit`), say first which ones
the recordings can determine (:func:`identifiability`), and read the recordings from run and sensor logs."""

from superball.sysid.data import Chunk, Recording, chunks, read_recording, simulate
from superball.sysid.identify import (
    ADEQUATE_CHI2,
    IDENTIFIABLE_SHARE,
    Assessment,
    Evaluator,
    FitResult,
    Identifiability,
    ParameterResult,
    Problem,
    assess,
    fit,
    identifiability,
    predict,
    prediction_error,
    robust_covariance,
)
from superball.sysid.params import KINDS, Parameter, apply, parse_params

__all__ = [
    "ADEQUATE_CHI2", "IDENTIFIABLE_SHARE", "KINDS", "Assessment", "Chunk", "Evaluator", "FitResult", "Identifiability", "Parameter",
    "ParameterResult", "Problem", "Recording", "apply", "assess", "chunks", "fit", "identifiability", "parse_params",
    "predict", "prediction_error", "read_recording", "robust_covariance", "simulate",
]  # fmt: skip

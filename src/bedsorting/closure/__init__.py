"""The two-layer trapping/saturation closure (Eqs. 1-4; docs/design.md sections 1-2).

Needs only numpy and onnxruntime.

* :mod:`~bedsorting.closure.physics` -- the formulas, one place each.
* :mod:`~bedsorting.closure.contract` -- input/output names, units, validation, the
  :class:`Closure` protocol.
* :class:`CuiClosure` -- analytic backend with fitted coefficient functions (JSON).
* :class:`OnnxClosure` -- the FNN (or any contract-following ONNX file).
* :func:`load_closure` -- the shipped default, ``"cui"``, or a path.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from bedsorting.closure import physics
from bedsorting.closure.contract import (CONTRACT_VERSION, INPUT_NAMES, INPUTS, OUTPUT_NAMES, OUTPUTS,
                                         BaseClosure, Closure, check_inputs)
from bedsorting.closure.cui import CuiClosure
from bedsorting.closure.onnx_backend import OnnxClosure

__all__ = ["CONTRACT_VERSION", "INPUT_NAMES", "OUTPUT_NAMES", "INPUTS", "OUTPUTS", "Closure",
           "BaseClosure", "CuiClosure", "OnnxClosure", "check_inputs", "load_closure",
           "default_model_path", "default_dataset_path", "physics"]

DEFAULT_MODEL_NAME = "default_closure.onnx"
DEFAULT_DATASET_NAME = "default_closure_dataset.csv"


def default_model_path() -> Path:
    """Where the shipped ONNX closure lives (it may not exist yet)."""
    return Path(str(resources.files("bedsorting.closure") / "data" / DEFAULT_MODEL_NAME))


def default_dataset_path() -> Path:
    """The shipped closure's data set (one row per settled DEM pulse; its JSON sidecar beside it)."""
    return default_model_path().with_name(DEFAULT_DATASET_NAME)


def load_closure(spec=None, **kwargs) -> Closure:
    """Return a closure backend.

    Parameters
    ----------
    spec : None, "cui", "onnx", or a path
        ``None``: the shipped default (the packaged ONNX model if present, else
        ``CuiClosure`` with the packaged parameters); ``"cui"``: ``CuiClosure``;
        ``"onnx"``: the packaged ONNX model; a ``.onnx`` path: ``OnnxClosure(path)``;
        a ``.json`` path: ``CuiClosure(path)``.
    **kwargs
        Passed to the backend's constructor.
    """
    if spec is None:
        path = default_model_path()
        return OnnxClosure(path, **kwargs) if path.is_file() else CuiClosure(**kwargs)
    if isinstance(spec, str) and spec.lower() == "cui":
        return CuiClosure(**kwargs)
    if isinstance(spec, str) and spec.lower() == "onnx":
        return OnnxClosure(default_model_path(), **kwargs)
    path = Path(spec)
    if path.suffix == ".onnx":
        return OnnxClosure(path, **kwargs)
    if path.suffix == ".json":
        return CuiClosure(path, **kwargs)
    raise ValueError(f"load_closure: {spec!r} is neither 'cui', 'onnx', nor a .onnx/.json path")

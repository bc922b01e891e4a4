"""``curiofly export RUN --format onnx``: the deployable policy as one ONNX file, checked with onnxruntime.

The graph has one input ``obs`` (batch, 38) float32 and one output ``action`` (batch, 4) float32 with a
dynamic batch axis; its metadata_props say what it computes, the opset, the names and where it came from.

Exporter: torch's TorchScript-based one (``dynamo=False``). The torch.export-based exporter, torch's
default since 2.9, needs the ``onnxscript`` package, which the ``export`` extra does not pull in; the
legacy path needs only torch and exports this graph (linear layers, tanh, clip, slice, concat) exactly.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from curiofly.export.deployable import (
    INPUT_NAME,
    OUTPUT_NAME,
    DeployablePolicy,
    PolicySource,
    check_outputs,
    metadata,
)
from curiofly.train.checkpoint import atomic_write_bytes

__all__ = ["OPSET", "onnx_bytes", "run_onnx", "write_onnx"]

OPSET = 17
"""ONNX opset of the export: onnxruntime >= 1.14 and most embedded runtimes (TensorRT 8.6+, ONNX Runtime
Mobile) run it."""


def onnx_bytes(policy: DeployablePolicy, source: PolicySource) -> bytes:
    """The serialised ONNX model of ``policy`` with its metadata."""
    import onnx

    buffer = io.BytesIO()
    example = torch.zeros(2, policy.obs_dim)
    with warnings.catch_warnings():  # the legacy exporter's deprecation notice: chosen on purpose (above)
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
        torch.onnx.export(
            policy,
            (example,),
            buffer,  # type: ignore[arg-type]  # the legacy exporter takes a file object
            dynamo=False,
            opset_version=OPSET,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
        )
    model = onnx.load_from_string(buffer.getvalue())
    model.doc_string = "curiofly deployable policy: raw observation -> motor commands in [-1, 1]"
    props = metadata(policy, source, "onnx", opset=OPSET, input_name=INPUT_NAME, output_name=OUTPUT_NAME)
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    return model.SerializeToString()


def run_onnx(model: bytes | str | Path, obs: np.ndarray) -> np.ndarray:
    """onnxruntime's outputs (M, A) of an ONNX ``model`` (bytes or a path) on ``obs`` (M, O)."""
    import onnxruntime as ort

    source: Any = model if isinstance(model, bytes) else str(model)
    session = ort.InferenceSession(source, providers=["CPUExecutionProvider"])
    return session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(obs, dtype=np.float32)})[0]


def write_onnx(policy: DeployablePolicy, source: PolicySource, out: Path, obs: np.ndarray) -> float:
    """Export ``policy`` to ``out`` once onnxruntime matches PyTorch on ``obs`` (M, O).

    Returns:
        The largest absolute difference found.

    Raises:
        ExportCheckError: a difference above `curiofly.export.deployable.TOLERANCE` (nothing written).
    """
    data = onnx_bytes(policy, source)
    with torch.no_grad():
        reference = policy(torch.from_numpy(obs)).numpy()
    worst = check_outputs(reference, run_onnx(data, obs), "the ONNX model (onnxruntime)")
    atomic_write_bytes(out, lambda f: f.write(data))
    return worst

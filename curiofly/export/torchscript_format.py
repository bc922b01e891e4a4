"""``curiofly export RUN --format torchscript``: the deployable policy as a TorchScript file.

For C++ programs linking libtorch (``torch::jit::load``) and Python without curiofly (``torch.jit.load``).
The module is traced (`torch.jit.trace`): its graph has no data-dependent branch, the batch size stays
free. The metadata is the extra file ``curiofly.json`` inside the archive. torch 2.13 marks TorchScript
deprecated (in favour of torch.export) but still writes and reads it; prefer ONNX for new deployments.
"""

from __future__ import annotations

import io
import json
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from curiofly.export.deployable import DeployablePolicy, PolicySource, check_outputs, metadata
from curiofly.train.checkpoint import atomic_write_bytes

__all__ = ["METADATA_FILE", "read_torchscript", "torchscript_bytes", "write_torchscript"]

METADATA_FILE = "curiofly.json"
"""The extra file of the archive that holds the export's metadata."""


@contextmanager
def _quiet() -> Iterator[None]:
    """Without TorchScript's own deprecation notices (torch 2.13), raised on every trace, save and load."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*torch\.jit\..*deprecated", category=DeprecationWarning)
        yield


def torchscript_bytes(policy: DeployablePolicy, source: PolicySource) -> bytes:
    """The serialised traced module of ``policy`` with its metadata."""
    example = torch.zeros(2, policy.obs_dim)
    checks = [(torch.zeros(1, policy.obs_dim),), (torch.randn(5, policy.obs_dim) * 3,)]
    buffer = io.BytesIO()
    extra = {METADATA_FILE: json.dumps(metadata(policy, source, "torchscript"), indent=1)}
    with _quiet():
        traced = torch.jit.trace(policy, example, check_inputs=checks)
        torch.jit.save(traced, buffer, _extra_files=extra)
    return buffer.getvalue()


def read_torchscript(data: bytes | str | Path) -> tuple[torch.jit.ScriptModule, dict[str, str]]:
    """(the loaded module, its metadata) of a TorchScript export (bytes or a path)."""
    extra = {METADATA_FILE: ""}
    stream = io.BytesIO(data) if isinstance(data, bytes) else io.BytesIO(Path(data).read_bytes())
    with _quiet():
        module = torch.jit.load(stream, map_location="cpu", _extra_files=extra)
    return module, json.loads(extra[METADATA_FILE] or "{}")


def write_torchscript(policy: DeployablePolicy, source: PolicySource, out: Path, obs: np.ndarray) -> float:
    """Export ``policy`` to ``out`` once the reloaded module matches it on ``obs`` (M, O).

    Returns:
        The largest absolute difference found.

    Raises:
        ExportCheckError: a difference above `curiofly.export.deployable.TOLERANCE` (nothing written).
    """
    data = torchscript_bytes(policy, source)
    module, _ = read_torchscript(data)
    x = torch.from_numpy(obs)
    with torch.no_grad():
        worst = check_outputs(policy(x).numpy(), module(x).numpy(), "the TorchScript module")
    atomic_write_bytes(out, lambda f: f.write(data))
    return worst

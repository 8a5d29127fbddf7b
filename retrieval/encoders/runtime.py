"""Where the image backbone and the MiniLM text encoder run: ONNX Runtime (default) or torch eager.

Why: on this 2-core machine the EfficientNet-Lite0 pass is most of the feature-extraction time, and
torch's eager depthwise convolutions are slow at one thread. The same network exported to ONNX and run by
ONNX Runtime measured about 4x faster per image at one thread (bench: `python -m bench.features`), with
outputs equal to float16 precision (max abs difference ~1e-4), so cached features do not depend on the
runtime and the cache version does not name it.

MiniLM's text tower likewise (retrieval/encoders/minilm.py): a query's text encoding was most of a ranking's
latency (bench: `python -m bench.ranking`), embeddings equal to float16 precision.

The export happens in memory, once per process and network, at first use (a few seconds); nothing is
written to disk and nothing is downloaded. Where onnxruntime is missing or the export fails, the torch
path is used and the reason is logged once.
"""

from __future__ import annotations

import io
import logging
import warnings
from collections.abc import Callable

import torch

log = logging.getLogger(__name__)

RUNTIMES = ("onnx", "torch")

Runner = Callable[[torch.Tensor], tuple[torch.Tensor, ...]]


def check_runtime(runtime: str) -> str:
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {RUNTIMES}, got {runtime!r}")
    return runtime


def onnx_session(module: torch.nn.Module, example: tuple[torch.Tensor, ...], input_names: list[str],
                 output_names: list[str], dynamic_axes: dict[str, dict[int, str]], threads: int | None,
                 what: str = "the backbone"):
    """An ONNX Runtime session running `module` (exported in memory from `example`); None (with the reason
    logged as "`what` runs in torch") where that is not possible here."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        log.warning("onnxruntime not available (%s); %s runs in torch", exc, what)
        return None
    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the legacy exporter's deprecation and constant-folding notes
            torch.onnx.export(module.eval(), example, buf, input_names=input_names, output_names=output_names,
                              dynamic_axes=dynamic_axes, opset_version=17, dynamo=False)
    except Exception as exc:  # noqa: BLE001 - any exporter failure means: run in torch
        log.warning("ONNX export failed (%s: %s); %s runs in torch", type(exc).__name__, exc, what)
        return None
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads or 0  # 0: ONNX Runtime's default (all cores)
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    return ort.InferenceSession(buf.getvalue(), options, providers=["CPUExecutionProvider"])


def onnx_runner(module: torch.nn.Module, example: torch.Tensor, n_outputs: int,
                threads: int | None) -> Runner | None:
    """A function running `module` (tensor -> tuple of `n_outputs` tensors) under ONNX Runtime, batch size
    free; None (with the reason logged) where that is not possible here."""
    names = [f"out{i}" for i in range(n_outputs)]
    session = onnx_session(module, (example,), ["x"], names, {"x": {0: "n"}, **{n: {0: "n"} for n in names}},
                           threads)
    if session is None:
        return None

    def run(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        arrays = session.run(names, {"x": x.contiguous().numpy()})
        return tuple(torch.from_numpy(a) for a in arrays)

    return run

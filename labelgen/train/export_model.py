"""`labelgen export-model`: a GESS checkpoint as one file that runs without labelgen, ONNX (torch.export ->
the ONNX exporter, dynamic batch and image size) or TorchScript (torch.jit.trace), keypoint selection included
(shipped.ShippedGESS: pad to 8, NMS, top-k; no subpixel refinement, as export-features)."""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch

from .. import __version__
from ..errors import ConfigError, LabelgenError
from ..files.atomic import atomic_open
from ..files.digest import content_digest
from ..files.writing import writing_into
from .shipped import PADDING_SCORE, ShippedGESS

FORMATS = ("onnx", "torchscript")
OPSET = 18  # GridSample (16) with every op GESS uses; onnxruntime >= 1.14 runs it
EXAMPLE_HW = (480, 640)  # the size traced or exported at when --size is not given
INPUTS, OUTPUTS = ("image",), ("keypoints", "scores", "descriptors")
METADATA_FILE = "labelgen.json"  # TorchScript extra file holding the metadata


def _metadata(checkpoint: Path, shipped: ShippedGESS, fmt: str, size) -> dict:
    return {"format": fmt, "labelgen": __version__, "checkpoint": str(checkpoint),
            "checkpoint_sha256": content_digest(checkpoint), "top_k": shipped.top_k, "nms": shipped.nms,
            "descriptor_dim": shipped.model.config.descriptor_dim, "padding_score": PADDING_SCORE,
            "image_size": list(size) if size else "dynamic", "opset": OPSET if fmt == "onnx" else None,
            "input": "image (B,3,H,W) float32 RGB in [0,1]",
            "outputs": "keypoints (B,top_k,2) xy px, scores (B,top_k) (padding_score: no keypoint), "
                       "descriptors (B,top_k,D) unit-norm"}


def _example(size, batch: int = 2) -> torch.Tensor:
    """A seeded (batch,3,H,W) image batch; batch 2, as torch.export specialises dimensions seen as 1."""
    return torch.rand(batch, 3, *(size or EXAMPLE_HW), generator=torch.Generator().manual_seed(0))


def _onnx(shipped: ShippedGESS, size, metadata: dict, handle) -> None:
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError:
        raise ConfigError("--format onnx needs onnx and onnxscript", hint='pip install "labelgen[export]"') from None
    from torch.export import Dim

    dims = {0: Dim("batch", min=1)}
    if size is None:  # padded to 8 inside the graph; torch.export proves the shapes for H = 8k - r
        dims |= {2: Dim("height", min=8), 3: Dim("width", min=8)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's FutureWarnings about torch internals
        program = torch.onnx.export(shipped, (_example(size),), dynamo=True, opset_version=OPSET,
                                    input_names=list(INPUTS), output_names=list(OUTPUTS),
                                    dynamic_shapes={"images": dims}, verbose=False)
    proto = program.model_proto
    for key, value in metadata.items():
        proto.metadata_props.add(key=key, value=json.dumps(value))
    handle.write(proto.SerializeToString())


def _torchscript(shipped: ShippedGESS, size, metadata: dict, handle) -> None:
    example = _example(size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TracerWarnings of Python ints; checked below instead
        traced = torch.jit.trace(shipped, example, check_trace=False)
    _check_trace(shipped, traced, size)
    torch.jit.save(traced, handle, _extra_files={METADATA_FILE: json.dumps(metadata)})


@torch.no_grad()
def _check_trace(shipped: ShippedGESS, traced, size) -> None:
    """The traced module on a batch of another size gives the eager module's keypoints: a trace that froze a
    shape would not (LabelgenError, an internal one)."""
    h, w = size or EXAMPLE_HW
    other = _example((h, w) if size else (h - 13, w + 21), batch=1 if size else 3)
    want, got = shipped(other), traced(other)
    if not all(a.shape == b.shape for a, b in zip(want, got)) or not torch.equal(want[0], got[0]):
        raise LabelgenError("the TorchScript trace does not generalise to another image size (a labelgen bug)",
                            kind="internal_error", hint="export with --size H W for a fixed size")


def export_model(checkpoint: str | Path, fmt: str, out: str | Path, *, size: tuple[int, int] | None = None,
                 top_k: int = 2048, nms: int = 4) -> dict:
    """Write the checkpoint's GESS with its keypoint selection to `out` (atomically) as ONNX or TorchScript;
    size: a fixed (H, W), else any size (ONNX: dynamic axes). Returns the metadata written with it."""
    from .export import load_model

    if fmt not in FORMATS:
        raise ConfigError(f"unknown --format {fmt!r}", hint=f"use {' or '.join(FORMATS)}")
    if top_k < 1 or nms < 0 or (size is not None and min(size) < 8):
        raise ConfigError("--top-k must be >= 1, --nms >= 0 and --size H W at least 8 x 8")
    checkpoint, out = Path(checkpoint), Path(out)
    shipped = ShippedGESS(load_model(checkpoint, "cpu"), top_k, nms).eval()
    metadata = _metadata(checkpoint, shipped, fmt, size)
    with writing_into(out.parent, f"writing {out.name}", "--out", "rerun"):
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(out) as handle:
            (_onnx if fmt == "onnx" else _torchscript)(shipped, size, metadata, handle)
    return metadata

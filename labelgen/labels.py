"""compute_labels: every label of the read contract (docs/labels.md section 7) from depth, K, classes, normals."""
from __future__ import annotations

import numpy as np

from .errors import ShapeError
from .fields import label_fields
from .ops.tensors import is_tensor
from .spec import IGNORE_CLASS, LabelSpec

_INTEGER_DTYPES = (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.int64, np.uint64)


def _host(x, name: str) -> np.ndarray:
    """Any array-like as a numpy array (CPU tensors without copy); non-numeric input is a ShapeError."""
    if is_tensor(x):
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as err:
        raise ShapeError(f"{name} must be a numeric array, got {type(x).__name__}: {err}") from None
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating) or arr.dtype.type in _INTEGER_DTYPES):
        raise ShapeError(f"{name} must be numeric, got dtype {arr.dtype}", hint="pass a float depth map")
    return arr


def _check_K(K, batch: int) -> np.ndarray:
    K = _host(K, "K").astype(np.float64)
    if K.shape != (batch, 3, 3):
        raise ShapeError(f"K must be 3x3 per image, got shape {K.shape} for {batch} image(s)", kind="bad_intrinsics",
                         hint="pass pinhole intrinsics [[fx,0,cx],[0,fy,cy],[0,0,1]] on the depth's grid")
    if not np.isfinite(K).all() or (K[:, 0, 0] <= 0).any() or (K[:, 1, 1] <= 0).any():
        raise ShapeError("K must be finite with fx > 0 and fy > 0", kind="bad_intrinsics")
    off = K[:, [0, 1, 2, 2], [1, 0, 0, 1]]
    if (np.abs(off) > 1e-9 * K[:, :1, 0]).any() or (np.abs(K[:, 2, 2] - 1) > 1e-9).any():
        raise ShapeError("K must be a zero-skew pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]",
                         kind="bad_intrinsics", hint="undistort to a PINHOLE camera first")
    return K


def _check_classes(classes: np.ndarray, shape) -> np.ndarray:
    if classes.shape != tuple(shape):
        raise ShapeError(f"classes must have the depth's shape {tuple(shape)}, got {classes.shape}")
    if not np.issubdtype(classes.dtype, np.integer):
        raise ShapeError(f"classes must be an integer map in {{0,1,2,3,255}}, got dtype {classes.dtype}")
    bad = (classes > 3) & (classes != IGNORE_CLASS)
    if bad.any():
        values = np.unique(classes[bad])[:8].tolist()
        raise ShapeError(f"classes hold values {values} outside {{0,1,2,3,255}}", kind="unknown_class",
                         hint="map category names to classes with labelgen.taxonomy first")
    return classes.astype(np.uint8, copy=False)


def _needed_ops(keys) -> list:
    """The label ops that produce `keys` and what they read, in table order (each op once)."""
    fields = label_fields()
    needed, ops = set(keys), []
    for field in reversed(fields):
        if field.name in needed and field.op not in ops:
            ops.append(field.op)
            needed.update(field.op.inputs)
    order = {f.op: i for i, f in reversed(list(enumerate(fields)))}
    return sorted(ops, key=order.__getitem__)


def _labels(depth, K, classes, normals, spec, keys):
    """The label math on one array kind (numpy or torch); inputs already checked. Only the ops that `keys`
    need run (the run skips the semantic-vector work: the reader derives it), and only `keys` are returned."""
    context = {"depth": depth, "K": K, "classes": classes, "normals": normals, "spec": spec}
    for op in _needed_ops(keys):
        context.update(zip(op.outputs, op.fn(*(context[name] for name in op.inputs))))
    return {key: context[key] for key in keys}


def label_keys() -> tuple[str, ...]:
    """Every label compute_labels returns: the fields with a label op, in table order (labelgen.fields)."""
    return tuple(f.name for f in label_fields())


LABEL_KEYS = label_keys()  # the built-in labels; register_field may add more, which label_keys() then lists


def _device_type(device, out_device) -> str:
    """'cpu', 'cuda', ... of a device name, torch.device or None (then depth's device, else the CPU)."""
    if device is None:
        return "cpu" if out_device is None else out_device.type
    return getattr(device, "type", None) or str(device).split(":")[0]


def compute_labels_batch(depth, K, *, classes=None, normals=None, spec: LabelSpec | None = None,
                         device=None, backend: str | None = None, keys=None) -> dict:
    """Labels for B same-size maps.

    depth: (B, H, W) float; K: (B, 3, 3); classes: (B, H, W) uint8 in {0,1,2,3,255} or None (all 255);
    normals: (B, H, W, 3) or None (computed from depth). Math runs on `device`, else on depth's device;
    CPU work runs as numpy + OpenCV unless backend='torch'. Returns the label keys as float32/bool/uint8
    arrays of depth's kind: numpy in -> numpy out, tensor in -> tensors on depth's device.
    keys: the subset of label_keys() to return, default all (the run stores fewer: the reader derives the rest).
    """
    keys = label_keys() if keys is None else tuple(keys)
    unknown = set(keys) - set(label_keys())
    if unknown:
        raise ValueError(f"unknown label keys {sorted(unknown)}; valid: {list(label_keys())}")
    spec = spec or LabelSpec()
    out_device = depth.device if is_tensor(depth) else None
    depth_np = _host(depth, "depth")
    if depth_np.ndim != 3:
        raise ShapeError(f"depth must be (B, H, W), got shape {depth_np.shape}")
    if depth_np.shape[1] < 3 or depth_np.shape[2] < 3:
        raise ShapeError(f"depth must be at least 3x3, got {depth_np.shape[1:]}")
    depth_np = depth_np.astype(np.float32, copy=False)
    K = _check_K(K, depth_np.shape[0])
    if classes is None:
        classes = np.full(depth_np.shape, IGNORE_CLASS, np.uint8)
    else:
        classes = _check_classes(_host(classes, "classes"), depth_np.shape)
    if normals is not None:
        normals = _host(normals, "normals").astype(np.float32, copy=False)
        if normals.shape != (*depth_np.shape, 3):
            raise ShapeError(f"normals must be (B, H, W, 3) = {(*depth_np.shape, 3)}, got {normals.shape}")
    if _device_type(device, out_device) == "cpu" and backend != "torch":
        result = _labels(depth_np, K, classes, normals, spec, keys)
        if out_device is None:
            return result
        import torch

        return {key: torch.from_numpy(np.ascontiguousarray(v)).to(out_device) for key, v in result.items()}
    import torch

    device = torch.device(device) if device is not None else (out_device or torch.device("cpu"))

    def put(x):
        return None if x is None else torch.as_tensor(x, device=device)
    result = _labels(put(depth_np), K, put(classes), put(normals), spec, keys)
    if out_device is None:
        return {key: v.cpu().numpy() for key, v in result.items()}
    return {key: v.to(out_device) for key, v in result.items()}


def compute_labels(depth, K, *, classes=None, normals=None, spec: LabelSpec | None = None,
                   device=None) -> dict[str, np.ndarray]:
    """Labels of one sample on depth's grid, as numpy arrays.

    depth: (H, W) float (invalid where <= 0 or not finite); K: (3, 3) on that grid;
    classes: (H, W) uint8 in {0,1,2,3,255} or None; normals: (H, W, 3) or None.
    Returns every label_keys() entry (docs/labels.md section 7).
    """
    depth = _host(depth, "depth")
    if depth.ndim != 2:
        raise ShapeError(f"depth must be (H, W), got shape {depth.shape}", hint="use compute_labels_batch for (B, H, W)")
    K = _host(K, "K")
    if K.shape != (3, 3):
        raise ShapeError(f"K must be 3x3, got shape {K.shape}", kind="bad_intrinsics")
    batched = compute_labels_batch(
        depth[None], K[None], classes=None if classes is None else _host(classes, "classes")[None],
        normals=None if normals is None else _host(normals, "normals")[None], spec=spec, device=device)
    return {key: value[0] for key, value in batched.items()}

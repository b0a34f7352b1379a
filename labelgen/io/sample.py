"""Load one manifest record into arrays on the image's native grid."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..spec import LabelSpec
from .depth import read_depth, sanitize_depth
from .grid import intrinsics_file, resample_to_grid, validate_K, validate_pose
from .images import read_image_file
from .manifest import SampleRecord
from .normals import read_normals
from .policy import InputPolicy, applied


@dataclass(eq=False)
class RawSample:
    """One sample's inputs on the image grid (H0, W0): image uint8 (H0, W0, 3) RGB; depth float32 (H0, W0),
    0 = invalid (None only until a teacher gives it: load_sample's depth_optional); K float64 (3, 3) native; pose float64 (4, 4) world-to-camera or None; normals float32
    (H0, W0, 3) camera frame towards the camera, (0, 0, 0) = invalid, or None; classes uint8 (H0, W0) in
    {0, 1, 2, 3, 255} or None; unmapped: category name -> pixel count of names no taxonomy table knows;
    sources: input name -> absolute path; image_jpeg: the image file's bytes when it is a JPEG (they decode
    to `image`), else None."""

    name: str
    image: np.ndarray
    depth: np.ndarray | None
    K: np.ndarray
    pose: np.ndarray | None = None
    normals: np.ndarray | None = None
    classes: np.ndarray | None = None
    unmapped: dict = field(default_factory=dict)
    sources: dict = field(default_factory=dict)
    image_jpeg: bytes | None = None


def load_sample(record: SampleRecord, root, *, taxonomy=None, spec: LabelSpec | None = None,
                policy: InputPolicy | None = None, depth_optional: bool = False) -> RawSample:
    """Read the image, depth, optional normals and segmentation of `record`, paths relative to `root`.

    Auxiliary maps of another size are resampled to the image grid by nearest neighbour (aspect mismatch
    above 1 % is an error). Every file must be a regular file inside `root` with at most policy.max_pixels
    pixels (labelgen.io.policy; default InputPolicy()). Raises InputError with a `kind` for every bad input.
    `taxonomy` defaults to labelgen.taxonomy.default_taxonomy(), `spec` to LabelSpec(). depth_optional: a
    record without depth loads with depth None (the run's teacher stage gives it, labelgen.teachers.stage).
    """
    with applied(policy, root):
        return _load(record, Path(root), taxonomy, spec, depth_optional)


def _load(record: SampleRecord, root: Path, taxonomy, spec: LabelSpec | None, depth_optional: bool) -> RawSample:
    spec = spec or LabelSpec()
    # paths are read as written (root / entry): the readers' checks see a symlink as such, not its target
    image_path = root / record.image
    image, image_jpeg = read_image_file(image_path)
    image_hw = image.shape[:2]
    sources = {"image": str(image_path.resolve())}
    K = validate_K(record.K, path=image_path, where=f"K of {record.name}", source=intrinsics_file(record, root))
    pose = validate_pose(record.pose, path=image_path, where=f"pose of {record.name}")

    depth = None
    if record.depth is not None:
        depth_path = root / record.depth
        depth = read_depth(depth_path, record.depth_format)
        depth = sanitize_depth(resample_to_grid(depth, image_hw, path=depth_path, what="depth"), path=depth_path)
        sources["depth"] = str(depth_path.resolve())
    elif not depth_optional:
        raise InputError(f"sample {record.name} has no depth input", path=image_path, kind="missing_depth",
                         hint="labels need a depth map; give 'depth' in the manifest, or take MoGe-2's with "
                              "teachers.normals.model=moge")

    normals = None
    if record.normals is not None:
        normals_path = root / record.normals["path"]
        normals = resample_to_grid(read_normals(normals_path, record.normals["format"]), image_hw,
                                   path=normals_path, what="normal map")
        sources["normals"] = str(normals_path.resolve())

    classes, unmapped = None, {}
    if record.segmentation is not None:
        from .segmentation import read_segmentation  # written alongside; imported late to keep io importable

        if taxonomy is None:
            from ..taxonomy import default_taxonomy

            taxonomy = default_taxonomy()
        result = read_segmentation(record.segmentation, root, image_hw, taxonomy, spec.unknown_class)
        classes, unmapped = result.classes, dict(result.unmapped)
        sources["segmentation"] = str((root / record.segmentation["path"]).resolve())

    return RawSample(name=record.name, image=image, depth=depth, K=K, pose=pose, normals=normals,
                     classes=classes, unmapped=unmapped, sources=sources, image_jpeg=image_jpeg)

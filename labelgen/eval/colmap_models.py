"""COLMAP models as the multi-image protocols use them (pycolmap.Reconstruction): a reference read and checked,
the image set a database is written from (posed from a reference, or unposed with COLMAP's EXIF-free default
cameras), and registered poses compared with a reference after a similarity alignment."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.colmap import load_model
from .images import ImageItem

DEFAULT_FOCAL_FACTOR = 1.2  # COLMAP's focal length without EXIF: 1.2 x the longer image side
MIN_IMAGES = 2


def read_reference(sparse_dir: Path, *, what: str = "--reference"):
    """The posed pycolmap.Reconstruction in `sparse_dir` (load_model's checks: readable, not truncated) with at
    least MIN_IMAGES registered images; InputError otherwise."""
    sparse_dir = Path(sparse_dir)
    if not sparse_dir.is_dir():
        raise InputError("COLMAP model folder not found", path=sparse_dir, kind="missing_input",
                         hint=f"{what} takes the folder holding cameras.bin, images.bin, points3D.bin (or .txt)")
    model = load_model(sparse_dir)
    if model.num_reg_images() < MIN_IMAGES:
        raise InputError(f"the model has {model.num_reg_images()} registered image(s); the protocol needs at "
                         f"least {MIN_IMAGES}", path=sparse_dir, kind="too_few_images",
                         hint="pass a model with several posed images")
    return model


def image_items(root: Path, names: list[str]) -> list[ImageItem]:
    """One ImageItem per image name (relative to root, the key and the stored name both). InputError when not
    one of them is a file: a wrong root, not missing images (those become failure rows)."""
    items = [ImageItem(name, Path(root) / name, name) for name in names]
    if items and not any(item.path.is_file() for item in items):
        raise InputError(f"none of the model's images is under the image folder (e.g. {names[0]})", path=root,
                         kind="missing_image",
                         hint="--images must be the folder the model's image names are relative to")
    return items


def posed_model(reference, names: list[str] | None = None):
    """A copy of `reference`'s registered images (only `names`, when given) with their cameras and world-to-camera
    poses, no points, one trivial rig per camera: what a database and the triangulator start from (ids kept)."""
    import pycolmap

    model = pycolmap.Reconstruction()
    kept = [image for image in reference.images.values() if image.has_pose
            and (names is None or image.name in names)]
    for camera_id in sorted({image.camera_id for image in kept}):
        model.add_camera_with_trivial_rig(reference.camera(camera_id))
    for image in sorted(kept, key=lambda image: image.image_id):
        model.add_image_with_trivial_frame(
            pycolmap.Image(name=image.name, camera_id=image.camera_id, image_id=image.image_id),
            image.cam_from_world())
    return model


def unposed_model(sizes: dict[str, tuple[int, int]], single_camera: bool = False):
    """Images (name -> native (W, H)) without poses, each with COLMAP's EXIF-free default camera (SIMPLE_RADIAL,
    focal 1.2 x the longer side, principal point at the centre), or one shared camera per image size."""
    import pycolmap

    model, cameras = pycolmap.Reconstruction(), {}
    for image_id, name in enumerate(sorted(sizes), start=1):
        width, height = sizes[name]
        key = (width, height) if single_camera else name
        if key not in cameras:
            cameras[key] = len(cameras) + 1
            model.add_camera_with_trivial_rig(pycolmap.Camera.create_from_model_name(
                cameras[key], "SIMPLE_RADIAL", DEFAULT_FOCAL_FACTOR * max(width, height), width, height))
        model.add_image_with_trivial_frame(pycolmap.Image(name=name, camera_id=cameras[key], image_id=image_id))
    return model


def rotation_error_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Angle (degrees) of the rotation between two (3, 3) rotations."""
    cos = (np.trace(R_est @ R_gt.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@dataclass
class PoseError:
    """A registered image's error against the reference: rotation (degrees), camera centre (model units)."""

    rotation_deg: float
    centre: float


def aligned_pose_errors(model, reference, max_centre_error: float) -> dict[str, PoseError] | None:
    """name -> PoseError of every image registered in both, after the similarity that best maps `model`'s camera
    centres onto the reference's (pycolmap.align_reconstructions_via_proj_centers, RANSAC at
    `max_centre_error` reference units); None when no alignment is found (fewer than 3 common images)."""
    import pycolmap

    aligned = pycolmap.Reconstruction(model)
    sim = pycolmap.align_reconstructions_via_proj_centers(aligned, reference, max_centre_error)
    if sim is None:
        return None
    aligned.transform(sim)
    truth = {image.name: image for image in reference.images.values() if image.has_pose}
    errors = {}
    for image in aligned.images.values():
        if image.has_pose and image.name in truth:
            gt = truth[image.name]
            errors[image.name] = PoseError(
                rotation_error_deg(image.cam_from_world().rotation.matrix(), gt.cam_from_world().rotation.matrix()),
                float(np.linalg.norm(image.projection_center() - gt.projection_center())))
    return errors


def scene_scale(reference) -> float:
    """Median distance of the reference's camera centres from their median: the unit alignment thresholds
    are a share of."""
    centres = np.array([image.projection_center() for image in reference.images.values() if image.has_pose])
    return float(np.median(np.linalg.norm(centres - np.median(centres, axis=0), axis=1))) or 1.0

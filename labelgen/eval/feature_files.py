"""features:FILE.h5 / hloc:FILE.h5: precomputed features read from an HDF5 file in labelgen's layout
(export-features: descriptors (N, D)) or hloc's (descriptors (D, N), keypoints on the stored image's grid),
capped to the spec's keypoints, and tied to the images they describe by the sha256 export-features records."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.digest import content_digest
from .feature_layout import FORMAT as LABELGEN_FORMAT
from .feature_layout import checked_features
from .hloc_layout import DIGEST_ATTR, from_hloc, is_hloc_shaped
from .hloc_layout import FORMAT as HLOC_FORMAT
from .images import ImageItem

LAYOUTS = ("auto", "labelgen", "hloc")
LAYOUT_HINT = "name the layout: hloc:FILE.h5 for hloc's (descriptors D x N), features:FILE.h5 otherwise"


def native_hw(path: Path) -> tuple[int, int]:
    """(H, W) of an image file: from the JPEG/PNG header, else by decoding it."""
    from ..io.images import image_size, read_image

    try:
        return image_size(path)
    except InputError as err:
        if err.kind != "unreadable_image":
            raise
        return read_image(path).shape[:2]


def size_wh(hw) -> np.ndarray:
    """[W, H] int64 of an (H, W)."""
    return np.array([hw[1], hw[0]], dtype=np.int64)


def capped(features: dict, max_keypoints: int | None) -> dict:
    """The best `max_keypoints` keypoints by score (stable: ties keep the file's order), with their rows."""
    if max_keypoints is None or len(features["keypoints"]) <= max_keypoints:
        return features
    keep = np.argsort(-features["scores"], kind="stable")[:max_keypoints]
    return {**features, **{key: features[key][keep] for key in ("keypoints", "scores", "descriptors")}}


class PrecomputedFeatures:
    """Groups of an HDF5 file, looked up by the image's stored_name, else by its key. layout "auto" reads the
    file's format attribute (export-features writes one), else each group's shapes."""

    precomputed = True

    def __init__(self, path: Path, *, max_keypoints: int | None = None, layout: str = "auto"):
        import h5py

        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        self.path, self.max_keypoints = Path(path), max_keypoints
        self.name = f"{'hloc' if layout == 'hloc' else 'features'}:{path}"
        if not self.path.is_file():
            raise InputError("features file not found", path=self.path, kind="missing_features",
                             hint="write it with `labelgen export-features` (or any tool using its layout)")
        try:
            self.h5 = h5py.File(self.path, "r")
        except OSError as err:
            raise InputError(f"cannot open features file: {err}", path=self.path,
                             kind="bad_features") from None
        stated = {LABELGEN_FORMAT: "labelgen", HLOC_FORMAT: "hloc"}.get(self.h5.attrs.get("format"))
        self.layout = stated if layout == "auto" else layout  # None: told by each group's shapes

    def fingerprint(self) -> dict:
        attrs = {key: value.tolist() if isinstance(value, (np.ndarray, np.generic)) else value
                 for key, value in self.h5.attrs.items()}
        return {"extractor": "features", "path": str(self.path.resolve()), **attrs,
                "max_keypoints": self.max_keypoints, "layout": self.layout or "auto"}

    def _group(self, item: ImageItem):
        """(name, group) of `item`; InputError when the file has none, or it is not a feature group."""
        import h5py

        name = next((n for n in (item.stored_name, item.key) if n in self.h5), None)
        if name is None:
            raise InputError(f"no features for {item.stored_name!r} (nor {item.key!r})", path=self.path,
                             kind="missing_features", hint="export the features of every evaluated image")
        group = self.h5[name]
        if not isinstance(group, h5py.Group) or "keypoints" not in group or "descriptors" not in group:
            raise InputError(f"{name!r} is not a group with keypoints and descriptors", path=self.path,
                             kind="bad_features", hint="write features in export-features' layout")
        return name, group

    def _is_hloc(self, name: str, group) -> bool:
        if self.layout is not None:
            return self.layout == "hloc"
        told = is_hloc_shaped(group["keypoints"].shape, group["descriptors"].shape)
        if told is None:
            raise InputError(f"group {name!r}: keypoints {group['keypoints'].shape} and descriptors "
                             f"{group['descriptors'].shape} do not tell labelgen's layout from hloc's",
                             path=self.path, kind="bad_features", hint=LAYOUT_HINT)
        return told

    def load(self, item: ImageItem) -> dict[str, np.ndarray]:
        """The stored features of `item` in labelgen's layout, capped to max_keypoints; InputError when the file
        has no group for it, or one not in the feature layout (feature_layout.py)."""
        name, group = self._group(item)
        stored = {key: group[key][()] for key in ("keypoints", "descriptors", "scores", "image_size")
                  if key in group}
        if self._is_hloc(name, group):
            stored = from_hloc(stored)
        native = size_wh(native_hw(item.path))
        keypoints = stored["keypoints"]
        features = {"keypoints": keypoints, "descriptors": stored["descriptors"],
                    "scores": stored.get("scores", np.ones(len(np.atleast_1d(keypoints)), np.float32)),
                    "image_size": stored.get("image_size", native), "native_size": native}
        return capped(checked_features(features, path=self.path, what=f"group {name!r}"), self.max_keypoints)

    def check_images(self, items: list[ImageItem]) -> None:
        """Refuse features exported from other images than these (InputError kind features_mismatch naming the
        first), by the sha256 each group records; say once how many groups record none (hloc's own files).
        Images without a group, or that cannot be read, are left to their pairs' failures."""
        unchecked, mismatched, checked = 0, [], 0
        for item in {item.key: item for item in items}.values():
            try:
                name, group = self._group(item)
            except InputError:
                continue
            stored = group.attrs.get(DIGEST_ATTR)
            actual = content_digest(item.path) if stored is not None else None
            if stored is None:
                unchecked += 1
            elif actual is not None:
                checked += 1
                if actual != str(stored):
                    mismatched.append((item, name, actual, str(stored)))
        if mismatched:
            item, name, actual, stored = mismatched[0]
            raise InputError(f"{len(mismatched)} of {checked} image(s) are not the ones these features were "
                             f"exported from; the first: {item.path} (group {name!r}) has sha256 {actual[:12]}..., "
                             f"the file recorded {stored[:12]}...", path=self.path, kind="features_mismatch",
                             hint="give the --root they were exported from, or export the features of these "
                                  "images again with labelgen export-features")
        if unchecked:
            print(f"labelgen eval: note: {unchecked} image(s) have no sha256 in {self.path} (not written by "
                  "labelgen export-features, e.g. hloc's own files): nothing shows that its features describe "
                  "these images", file=sys.stderr)

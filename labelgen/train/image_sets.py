"""Which images `labelgen export-features --images X` describes, and the sentence saying so: the images of a layout
labelgen knows (a COLMAP model's, a folder layout's images/, a MegaDepth tree's dense*/imgs, a manifest's),
else every image file under a folder, or the lines of a text list. Names are paths relative to the folder given
(a manifest's: relative to its root), the names `labelgen eval --root` looks features up by."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from .export import list_images

Listed = tuple[str, Path, "str | None"]  # (name, path, where: "line N of LIST" for a list line, else None)


@dataclass(frozen=True)
class ImageSet:
    """The images to describe and what they are, in words ("a MegaDepth tree: 6 images in 2 dense*/imgs")."""

    listed: list[Listed]
    description: str


def _under(root: Path, paths) -> list[Listed]:
    return [(path.relative_to(root).as_posix(), path, None) for path in sorted(paths)]


def _colmap_images(root: Path) -> ImageSet | None:
    """The registered images of root/sparse (a COLMAP model) found in root/images."""
    sparse, images = root / "sparse", root / "images"
    if not (images.is_dir() and any((sparse / f"images.{suffix}").is_file() for suffix in ("bin", "txt"))):
        return None
    from ..io.colmap import load_model

    model = load_model(sparse)
    listed = _under(root, (images / image.name for image in model.images.values()))
    return ImageSet(listed, f"a COLMAP model: the {len(listed)} images of {sparse.name}/ in {images.name}/")


def _folder_images(root: Path) -> ImageSet | None:
    from ..io.indexing import IMAGE_SUFFIXES

    images = root / "images"
    if not images.is_dir():
        return None
    listed = _under(root, (p for p in images.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()))
    return ImageSet(listed, f"a folder layout: the {len(listed)} images in images/")


def _megadepth_images(root: Path) -> ImageSet | None:
    from ..io.indexing import IMAGE_SUFFIXES
    from ..io.megadepth import MEGADEPTH_DIR

    dense = sorted((root / MEGADEPTH_DIR).glob("*/dense*/imgs"))
    if not dense:
        return None
    listed = _under(root, (p for folder in dense for p in folder.iterdir()
                           if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()))
    return ImageSet(listed, f"a MegaDepth tree: the {len(listed)} images in {len(dense)} "
                            f"{MEGADEPTH_DIR}/*/dense*/imgs folder(s)")


def _manifest_images(manifest: Path, root: Path | None) -> ImageSet:
    from ..io.manifest import read_manifest

    root = manifest.parent if root is None else root
    records = read_manifest(manifest)
    listed = [(record.image, root / record.image, f"sample {record.name} of {manifest.name}") for record in records]
    return ImageSet(listed, f"a manifest: the images of its {len(records)} samples, under {root}")


def image_set(images: Path, root: Path | None = None) -> ImageSet:
    """The images `images` (a folder, a manifest .jsonl, a text list) stands for; `root` resolves a manifest's
    image paths (default: its folder). InputError when there are none, or `root` comes without a manifest."""
    images = Path(images)
    if images.is_file() and images.suffix == ".jsonl":
        found = _manifest_images(images, root)
    elif root is not None:
        raise InputError("--root resolves a manifest's image paths; --images is not a manifest (.jsonl)",
                         path=images, kind="missing_input", hint="drop --root, or give --images MANIFEST.jsonl")
    elif images.is_dir():
        found = _colmap_images(images) or _folder_images(images) or _megadepth_images(images)
        if found is None:
            listed = list_images(images)
            folders = len({path.parent for _, path, _ in listed})
            found = ImageSet(listed, f"no layout labelgen knows (images/, sparse/ + images/, MegaDepth_v1/*/dense*"
                                     f"/imgs): every image file under it, {len(listed)} in {folders} folder(s)")
    else:
        listed = list_images(images)
        found = ImageSet(listed, f"a list: its {len(listed)} image line(s)")
    if not found.listed:
        raise InputError(f"no images found in {found.description}", path=images, kind="missing_input")
    return found

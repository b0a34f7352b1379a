"""Write features files that features:FILE.h5 (feature_files.py) and hloc read back: labelgen's layout
(export-features' own, descriptors (N, D) on the grid detected on) or hloc's (hloc_layout.py), each group with the
sha256 of the image it describes; and hloc's matches.h5 for a list of pairs. Files are written whole or not at
all (a temp file renamed over the target)."""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from ..errors import InputError
from ..files.atomic import atomic_path
from ..files.digest import content_digest
from .feature_layout import FORMAT as LABELGEN_FORMAT
from .hloc_layout import DIGEST_ATTR, hloc_group, matches0, names_to_pair
from .hloc_layout import FORMAT as HLOC_FORMAT

LAYOUT_FORMATS = {"labelgen": LABELGEN_FORMAT, "hloc": HLOC_FORMAT}
LABELGEN_KEYS = ("keypoints", "scores", "descriptors", "image_size")


class FeatureFileWriter:
    """add(name, features, digest) one image's checked features (feature_layout.py) as group `name`."""

    def __init__(self, h5, layout: str):
        self.h5, self.layout = h5, layout
        self.descriptor_dim: int | None = None

    def add(self, name: str, features: dict, digest: str | None) -> None:
        if self.layout == "hloc":
            datasets, uncertainty = hloc_group(features)
        else:
            datasets, uncertainty = {key: features[key] for key in LABELGEN_KEYS}, None
        group = self.h5.create_group(name)
        for key, value in datasets.items():
            group.create_dataset(key, data=value)
        if uncertainty is not None:
            group["keypoints"].attrs["uncertainty"] = uncertainty
        if digest is not None:
            group.attrs[DIGEST_ATTR] = digest
        if self.descriptor_dim is None:
            self.descriptor_dim = int(features["descriptors"].shape[1])


@contextlib.contextmanager
def feature_file(path: Path, layout: str, attrs: dict) -> Iterator[FeatureFileWriter]:
    """A FeatureFileWriter on a new HDF5 file at `path` in `layout` (labelgen | hloc), file attributes `attrs`
    plus format and descriptor_dim; the file appears whole when the block ends without an error."""
    import h5py

    if layout not in LAYOUT_FORMATS:
        raise ValueError(f"layout must be one of {tuple(LAYOUT_FORMATS)}, got {layout!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        writer = FeatureFileWriter(h5, layout)
        h5.attrs.update({"format": LAYOUT_FORMATS[layout], **attrs})
        yield writer
        if writer.descriptor_dim is not None:
            h5.attrs["descriptor_dim"] = writer.descriptor_dim


def read_pair_list(path: Path) -> list[tuple[str, str]]:
    """hloc's pairs file: "name0 name1" a line (blank lines and # lines skipped); InputError naming the line
    otherwise."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read the pair list: {err}", path=path, kind="missing_input") from None
    pairs = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) != 2:
            raise InputError(f"line {number}: expected two image names, got {len(fields)} field(s)", path=path,
                             kind="bad_pairs", hint='hloc\'s format: "name0 name1" a line')
        pairs.append((fields[0], fields[1]))
    return pairs


def write_matches(path: Path, pairs: Iterable[tuple[str, str]], features_of: Callable[[str], dict | None],
                  matcher, attrs: dict) -> dict:
    """hloc's matches.h5 at `path`: for each (name0, name1), matcher(descriptors0, descriptors1) under
    names_to_pair (a pair listed twice, either way round, once). features_of(name) gives an image's features, or
    None when it has none (that pair is skipped and counted). -> {"written": n, "skipped": [(name0, name1)]}."""
    import h5py

    written, skipped, seen = 0, [], set()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs.update({"format": "hloc-matches", **attrs})
        for name0, name1 in pairs:
            if (name0, name1) in seen or (name1, name0) in seen:
                continue
            seen.add((name0, name1))
            features0, features1 = features_of(name0), features_of(name1)
            if features0 is None or features1 is None:
                skipped.append((name0, name1))
                continue
            matches = matcher(features0["descriptors"], features1["descriptors"])
            try:
                indices, scores = matches0(matches, len(features0["keypoints"]))
            except ValueError as err:
                raise InputError(f"pair {name0} {name1}: {err}", path=path, kind="bad_features",
                                 hint="export at most 32767 keypoints per image for hloc's matches") from None
            group = h5.create_group(names_to_pair(name0, name1))
            group.create_dataset("matches0", data=indices)
            group.create_dataset("matching_scores0", data=scores)
            written += 1
    return {"written": written, "skipped": skipped}



def export_matches(features_path: Path, pairs: list[tuple[str, str]], out: Path, matcher) -> dict:
    """hloc's matches.h5 at `out` for `pairs` (image names), from a features file this module wrote (either
    layout). -> write_matches' summary."""
    import h5py

    with h5py.File(features_path, "r") as h5:
        hloc = h5.attrs.get("format") == HLOC_FORMAT

        def features_of(name: str) -> dict | None:
            group = h5.get(name)
            if not isinstance(group, h5py.Group):
                return None
            descriptors = group["descriptors"][()]
            return {"keypoints": group["keypoints"][()], "descriptors": descriptors.T if hloc else descriptors}

        return write_matches(out, pairs, features_of, matcher,
                             {"features": str(features_path), "matcher": matcher.name})


def export_evaluated(path: Path, source, items: list, pairs: list[tuple], layout: str, matcher) -> list[Path]:
    """An evaluation's features of `items` (ImageItems) as its FeatureSource `source` gives them (the eval
    cache) into `path`, a group per image's stored_name (the name under --root), and hloc's matches of `pairs`
    ((ImageItem, ImageItem) tuples) beside it (PATH-matches.h5). Images that could not be described are left
    out (their pairs too). -> both paths."""
    import json

    items = {item.stored_name: item for item in items}
    attrs = {"extractor": source.extractor.name,
             "fingerprint": json.dumps(source.extractor.fingerprint(), sort_keys=True, default=str)}
    with feature_file(path, layout, attrs) as writer:
        for name, item in items.items():
            try:
                features = source.get(item)
            except InputError:
                continue
            writer.add(name, features, source.digests.get(item.key) or content_digest(item.path))
    matches = path.with_name(f"{path.stem}-matches.h5")
    export_matches(path, [tuple(item.stored_name for item in pair) for pair in pairs], matches, matcher)
    return [path, matches]

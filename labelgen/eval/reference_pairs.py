"""Which reference images go together, from a COLMAP model: the pairs re-triangulation matches and the images a
held-out one is localised against. By covisibility (3D points two images both observe, as hloc's
pairs_from_covisibility), or, for a model without points, by the distance of the camera centres."""
from __future__ import annotations

from collections import Counter

import numpy as np

TRIANGULATION_NEIGHBOURS = 20  # hloc's default for the reference's covisibility pairs


def _ranked(reference) -> dict[str, list[str]]:
    """name -> the other registered images, the most covisible (else the nearest) first."""
    images = {image.image_id: image for image in reference.images.values() if image.has_pose}
    shared: Counter = Counter()
    for point in reference.points3D.values():
        seen = sorted({element.image_id for element in point.track.elements} & images.keys())
        shared.update((a, b) for k, a in enumerate(seen) for b in seen[k + 1:])
    centres = {image_id: image.projection_center() for image_id, image in images.items()}
    ranked = {}
    for image_id, image in images.items():
        def order(other: int, image_id=image_id) -> tuple:
            common = shared[min(image_id, other), max(image_id, other)]
            return -common, float(np.linalg.norm(centres[other] - centres[image_id])), images[other].name

        others = sorted((other for other in images if other != image_id), key=order)
        if shared:  # with points, images sharing none are not neighbours
            others = [o for o in others if shared[min(image_id, o), max(image_id, o)] > 0]
        ranked[image.name] = [images[other].name for other in others]
    return ranked


def covisible_neighbours(reference, k: int) -> dict[str, list[str]]:
    """name -> its k best neighbours among the model's registered images."""
    return {name: others[:k] for name, others in _ranked(reference).items()}


def reference_pairs(reference, k: int = TRIANGULATION_NEIGHBOURS) -> list[tuple[str, str]]:
    """Unordered pairs of every registered image with its k best neighbours, each once, sorted."""
    pairs = {tuple(sorted((name, other))) for name, others in covisible_neighbours(reference, k).items()
             for other in others}
    return sorted(pairs)

"""PairDataset: co-visible image pairs with correspondences from depth, K and pose (MTLDesc's protocol),
optionally mixed with synthetic-homography pairs (MTLDesc's "synthesis" items)."""
from __future__ import annotations

import numpy as np
import torch

from ...errors import ConfigError, InputError
from ...ops.homographies import sample_homography
from .geometry import correspondences, grid_points, not_search_mask
from .sampling import check_hw, check_range, item_rng, random_scale, random_window, source_size, window_about
from .source import LazySource, PairedDataset, windowed_view
from .transforms import apply_homography, crop_resize, hflip, warp_homography
from .views import view_to_tensors


def pixel_centres(hw: tuple[int, int]) -> np.ndarray:
    """(H*W, 2) f32 xy of every pixel centre, row-major."""
    ys, xs = np.mgrid[0:hw[0], 0:hw[1]]
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)


def _inside_at(mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """mask (H, W) bool at the pixel nearest each xy (N, 2); False outside the grid or non-finite."""
    h, w = mask.shape
    finite = np.all(np.isfinite(xy), axis=1)
    xi = np.rint(np.where(finite, xy[:, 0], -1)).astype(np.int64)
    yi = np.rint(np.where(finite, xy[:, 1], -1)).astype(np.int64)
    ok = finite & (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.zeros(len(xy), bool)
    out[ok] = mask[yi[ok], xi[ok]]
    return out


class PairDataset(torch.utils.data.Dataset):
    """Map-style dataset of image pairs; an item is {"view0": V, "view1": V, "corr": C}.

    V: views.view_to_tensors of each crop. C: pts0 (N, 2) f32 xy in view0's crop, pts1 (N, 2) f32 their
    matches in view1's crop (0 where invalid), valid (N,) bool, not_search (N, N) bool
    (geometry.not_search_mask); N = grid rows x cols, one random point per cell.
    With dense=True also dense_pts1 (H, W, 2) f32 and dense_valid (H, W) bool: the match of every
    view0 pixel. With homography_prob > 0 also synthetic () bool: True for homography items.

    source: labelgen output directory (opened lazily per worker) or a PairedDataset object.
    overlap: keep pairs of ds.pairs with overlap in [low, high]. crop: (H, W) of both crops, each
    centred on the projection of one random shared point (MTLDesc), shifted to stay in the image;
    an image smaller than the crop is padded at the right / bottom (keypoint_valid and the *_valid
    masks are False there). scale_range: per-view log-uniform resize before the crop (K exact).
    flip_prob: chance to mirror both views together (pose updated, correspondences stay exact).
    depth_rel_tol: a match is valid when view1's depth is within this fraction of the reprojected z.
    A pair with no co-visible point falls back to centred crops; its correspondences are all invalid.
    Items depend on (seed, epoch, index) only; set_epoch(e) draws new crops and points.
    """

    def __init__(self, source, *, crop: tuple[int, int] = (400, 400), overlap: tuple[float, float] = (0.5, 1.0),
                 grid: tuple[int, int] = (20, 20), depth_rel_tol: float = 0.1, not_search_radius: float = 16.0,
                 scale_range: tuple[float, float] = (1.0, 1.0), flip_prob: float = 0.0, dense: bool = False,
                 homography_prob: float = 0.0, homography_ranges: dict | None = None,
                 covisible_stride: int = 8, seed: int = 0):
        self.crop = check_hw("crop", crop)
        self.grid = (int(grid[0]), int(grid[1]))
        if min(self.grid) < 1:
            raise ConfigError(f"grid={grid!r} needs at least one cell per side")
        self.overlap = check_range("overlap", overlap, 0.0, 1.0)
        self.scale_range = check_range("scale_range", scale_range, 1e-3, 1e3)
        for name, value in (("flip_prob", flip_prob), ("homography_prob", homography_prob)):
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name}={value} must be in [0, 1]")
        if depth_rel_tol <= 0 or not_search_radius < 0 or covisible_stride < 1:
            raise ConfigError("depth_rel_tol must be > 0, not_search_radius >= 0, covisible_stride >= 1")
        self.depth_rel_tol, self.not_search_radius = float(depth_rel_tol), float(not_search_radius)
        self.flip_prob, self.homography_prob = float(flip_prob), float(homography_prob)
        self.homography_ranges = dict(homography_ranges or {})
        self.dense, self.covisible_stride = bool(dense), int(covisible_stride)
        self.seed, self.epoch = int(seed), 0
        self._source = LazySource(source)
        dataset = self._source.get_checked(PairedDataset)
        names = set(dataset.names)
        lo, hi = self.overlap
        every = list(dataset.pairs)
        self.pairs = [(i, j, float(o)) for i, j, o in every if lo <= o <= hi and i in names and j in names]
        self.has_semantic_labels = dataset.has_semantic_labels()
        self._source.release()
        if not self.pairs:
            raise ConfigError(f"{self._source.describe()}: none of its {len(every)} pairs has overlap in "
                              f"[{lo}, {hi}] with both images present",
                              hint="widen `overlap`, or check that `labelgen run` stored the pair index")

    @classmethod
    def from_config(cls, source, data, seed: int = 0) -> PairDataset:
        """The dataset a trainer config's `data` section (labelgen.train.train_recipe.DataConfig) describes."""
        return cls(source, crop=(data.crop, data.crop), grid=(data.grid, data.grid), overlap=tuple(data.overlap),
                   scale_range=tuple(data.scale_range), flip_prob=data.flip_prob,
                   homography_prob=data.homography_prob, depth_rel_tol=data.depth_rel_tol,
                   not_search_radius=data.not_search_radius, seed=seed)

    def describe(self) -> str:
        return self._source.describe()

    def __len__(self) -> int:
        return len(self.pairs)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __getitem__(self, index: int) -> dict:
        rng = item_rng(self.seed, self.epoch, index)
        name0, name1, _ = self.pairs[index]
        dataset = self._source.get()
        if self.homography_prob > 0 and rng.random() < self.homography_prob:
            return self._synthetic_item(rng, dataset, name0)
        return self._real_item(rng, dataset, name0, name1)

    # --------------------------------------------------------------------- real pairs
    def _covisible_centres(self, rng, view0: dict, view1: dict):
        """A random shared point: its xy in view0 and in view1 (full-resolution pixels), or None when the views
        share none. view0, view1: geometry on the grid of every covisible_stride-th pixel."""
        depth = view0["depth"]
        # every pixel with depth, in row-major order (one without has no match: sample_depth needs its own depth)
        ys, xs = np.divmod(np.flatnonzero(np.isfinite(depth) & (depth > 0)), depth.shape[1])
        xy0 = np.stack([xs, ys], axis=1).astype(np.float32)
        xy1, valid = correspondences(xy0, view0, view1, self.depth_rel_tol)
        if not valid.any():
            return None
        k = rng.choice(np.flatnonzero(valid))  # the same draw as over every pixel
        s = self.covisible_stride  # coarse pixel x is full pixel s x + s // 2
        return xy0[k] * s + s // 2, xy1[k] * s + s // 2

    def _real_item(self, rng, dataset, name0: str, name1: str) -> dict:
        stride = self.covisible_stride
        geometry = dataset.read_geometry(name0, stride), dataset.read_geometry(name1, stride)  # coarse depth, K, pose
        for view in geometry:
            if view["pose"] is None:
                raise InputError(f"sample {view['name']!r} has no pose, so its pair has no correspondences",
                                 hint="drop it from the pairs, or give the manifest a pose", kind="missing_pose")
        scales = random_scale(rng, self.scale_range), random_scale(rng, self.scale_range)
        centres = self._covisible_centres(rng, *geometry)
        crops = []
        for k, name in enumerate((name0, name1)):
            hw = dataset.shape_of(name)
            size = source_size(self.crop, scales[k])
            centre = centres[k] if centres is not None else ((hw[1] - 1) / 2, (hw[0] - 1) / 2)
            view, x0, y0 = windowed_view(dataset, name, *window_about(centre, hw, size), size)
            crops.append(crop_resize(view, x0, y0, size[1], size[0], self.crop))
        if rng.random() < self.flip_prob:
            crops = [hflip(view) for view in crops]
        pts0 = grid_points(rng, self.crop, self.grid)
        pts1, valid = correspondences(pts0, crops[0], crops[1], self.depth_rel_tol)
        corr = self._corr(pts0, pts1, valid)
        if self.dense:
            dense1, dense_valid = correspondences(pixel_centres(self.crop), crops[0], crops[1], self.depth_rel_tol)
            corr.update(self._dense(dense1, dense_valid))
        return self._item(crops, corr, synthetic=False)

    # --------------------------------------------------------------------- synthetic pairs
    def _synthetic_item(self, rng, dataset, name: str) -> dict:
        scale = random_scale(rng, self.scale_range)
        size = source_size(self.crop, scale)
        view, x0, y0 = windowed_view(dataset, name, *random_window(rng, dataset.shape_of(name), size), size)
        view0 = crop_resize(view, x0, y0, size[1], size[0], self.crop)
        if rng.random() < self.flip_prob:
            view0 = hflip(view0)
        H = sample_homography(rng, self.crop, **self.homography_ranges)
        view1 = warp_homography(view0, H)

        def match(xy0):
            xy1 = apply_homography(H, xy0)
            valid = _inside_at(view0["inside"], xy0) & _inside_at(view1["inside"], xy1)
            return np.where(valid[:, None], xy1, 0.0).astype(np.float32), valid

        pts0 = grid_points(rng, self.crop, self.grid)
        corr = self._corr(pts0, *match(pts0))
        if self.dense:
            corr.update(self._dense(*match(pixel_centres(self.crop))))
        return self._item([view0, view1], corr, synthetic=True)

    # --------------------------------------------------------------------- output
    def _corr(self, pts0, pts1, valid) -> dict:
        return {"pts0": torch.from_numpy(pts0), "pts1": torch.from_numpy(pts1), "valid": torch.from_numpy(valid),
                "not_search": torch.from_numpy(not_search_mask(pts1, valid, self.not_search_radius))}

    def _dense(self, xy1, valid) -> dict:
        h, w = self.crop
        return {"dense_pts1": torch.from_numpy(xy1.reshape(h, w, 2)),
                "dense_valid": torch.from_numpy(valid.reshape(h, w))}

    def _item(self, views, corr: dict, *, synthetic: bool) -> dict:
        if self.homography_prob > 0:
            corr["synthetic"] = torch.tensor(synthetic)
        return {"view0": view_to_tensors(views[0]), "view1": view_to_tensors(views[1]), "corr": corr}

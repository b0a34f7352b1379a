"""Trainer data: ShardDataset (single views), PairDataset (pairs + correspondences), loader helpers."""
from .geometry import correspondences, grid_points, not_search_mask, reproject, sample_depth
from .loader import collate, make_loader, seed_worker
from .pair_dataset import PairDataset
from .shard_dataset import ShardDataset
from .transforms import crop_resize, hflip, warp_homography
from .views import view_from_sample, view_keys, view_to_tensors

__all__ = ["PairDataset", "ShardDataset", "collate", "correspondences", "crop_resize", "grid_points",
           "hflip", "make_loader", "not_search_mask", "reproject", "sample_depth", "seed_worker",
           "view_from_sample", "view_keys", "view_to_tensors", "warp_homography"]

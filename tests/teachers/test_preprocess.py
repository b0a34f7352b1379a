"""Mask2Former's torch preprocessing (teachers/preprocess.py) against transformers' PIL image processor."""
import numpy as np
import pytest
import torch

from labelgen.errors import ConfigError
from labelgen.teachers.preprocess import image_preprocess

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                                  reason="needs a CUDA device"))]
SIZES = [(48, 64), (64, 48), (37, 101), (120, 90), (827, 1242), (300, 300)]


def processor(**kwargs):
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil

    return Mask2FormerImageProcessorPil(**kwargs)


def images(hw, n=2, seed=0):
    """Random texture plus sharp edges (what antialiasing and rounding differ on), uint8 (n, H, W, 3)."""
    rng = np.random.default_rng(seed)
    out = rng.integers(0, 256, (n, *hw, 3), dtype=np.uint8)
    out[:, : hw[0] // 3] = (250, 5, 128)
    return out


@pytest.mark.parametrize("config", [
    {"size": {"shortest_edge": 384, "longest_edge": 1333}},
    {"size": {"shortest_edge": 800, "longest_edge": 1333}},
    {"size": {"shortest_edge": 64, "longest_edge": 96}},
    {"size": {"shortest_edge": 384, "longest_edge": 512}, "size_divisor": 0, "resample": 3},
    {"size": {"height": 96, "width": 128}, "image_mean": [0.5, 0.5, 0.5], "image_std": [0.25, 0.5, 1.0]},
    {"size": {"shortest_edge": 384, "longest_edge": 1333}, "do_normalize": False, "resample": 0},
    {"size": {"max_height": 100, "max_width": 90}},
], ids=["384", "800", "tiny", "bicubic-no-divisor", "fixed-size", "nearest-unnormalised", "max-height-width"])
@pytest.mark.parametrize("hw", SIZES, ids=[f"{h}x{w}" for h, w in SIZES])
@pytest.mark.parametrize("device", DEVICES)
def test_equal_to_transformers_processor_within_one_level(config, hw, device, tmp_path):
    theirs_processor = processor(**config)
    batch = images(hw)
    theirs = theirs_processor(images=list(batch), return_tensors="pt")
    ours = {key: value.cpu() for key, value in image_preprocess(theirs_processor, tmp_path)(batch, device).items()}
    assert ours["pixel_values"].shape == theirs["pixel_values"].shape
    assert ours["pixel_values"].dtype == torch.float32
    torch.testing.assert_close(ours["pixel_mask"], theirs["pixel_mask"], rtol=0, atol=0)
    # back in 0..1 units (the normalisation undone): every pixel within 1/255
    scale = (torch.tensor(config.get("image_std", [0.229, 0.224, 0.225])).view(1, 3, 1, 1)
             if config.get("do_normalize", True) else torch.ones(1, 3, 1, 1))
    difference = ((ours["pixel_values"] - theirs["pixel_values"]) * scale).abs()
    assert difference.max().item() <= 1 / 255 + 1e-6, difference.max().item() * 255


def test_padding_to_a_pad_size_marks_the_image_in_the_pixel_mask(tmp_path):
    theirs_processor = processor(size={"shortest_edge": 64, "longest_edge": 96}, pad_size={"height": 100, "width": 128})
    batch = images((48, 64))
    theirs = theirs_processor(images=list(batch), return_tensors="pt")
    ours = image_preprocess(theirs_processor, tmp_path)(batch, "cpu")
    assert ours["pixel_values"].shape == theirs["pixel_values"].shape == (2, 3, 100, 128)
    torch.testing.assert_close(ours["pixel_mask"], theirs["pixel_mask"], rtol=0, atol=0)
    assert (ours["pixel_values"][:, :, 64:] == 0).all()


def test_a_pad_size_smaller_than_the_resized_image_is_a_config_error_naming_the_folder(tmp_path):
    """transformers' processor refuses it (negative padding); cropping the image to it would be silent."""
    small = processor(size={"shortest_edge": 64, "longest_edge": 96}, pad_size={"height": 60, "width": 128})
    with pytest.raises(ConfigError, match="pad_size 60x128 is smaller than an image resized to 64x96") as err:
        image_preprocess(small, tmp_path)(images((48, 64)), "cpu")
    assert err.value.kind == "bad_checkpoint" and str(tmp_path) in str(err.value)


def test_a_resample_without_a_torch_twin_is_a_config_error_naming_the_folder(tmp_path):
    with pytest.raises(ConfigError, match="lanczos has no torch equivalent") as err:
        image_preprocess(processor(resample=1), tmp_path)
    assert err.value.kind == "bad_checkpoint" and str(tmp_path) in str(err.value)


def test_the_torch_inputs_are_in_mask2former_s_provenance_so_earlier_cache_entries_are_not_reused(
        mask2former_checkpoint):
    """Outputs of the PIL processor's inputs (cached, or in a half-done run) differ a little: the fingerprint
    that names the cache entries and the run's provenance change with the inputs."""
    import hashlib
    import json

    from labelgen.teachers.registry import resolve_teacher
    from labelgen.teachers.teacher_section import SegmentationTeacherConfig

    cfg = SegmentationTeacherConfig(model="mask2former", checkpoint=str(mask2former_checkpoint[0]))
    teacher = resolve_teacher("segmentation", cfg, allow_download=False)
    provenance = teacher.provenance()
    assert "preprocess.py" in provenance["inputs"]
    earlier = {k: v for k, v in provenance.items() if k not in ("checkpoint", "inputs")}
    assert teacher.fingerprint != hashlib.sha256(json.dumps(earlier, sort_keys=True).encode()).hexdigest()[:20]

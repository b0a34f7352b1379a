import cv2
import numpy as np
import pytest
import torch

from labelgen.errors import ConfigError
from labelgen.io.moge import read_moge_mask, read_moge_normals
from labelgen.teachers.moge import MoGeNormals, labelgen_normals, load_moge_model
from labelgen.teachers.registry import loaded_teacher, resolve_teacher
from labelgen.teachers.teacher_section import NormalsTeacherConfig

from .tiny import tiny_moge_config

CONFIG = NormalsTeacherConfig(model="moge", num_tokens=64, batch_size=2)


def images(n=2, hw=(48, 64), seed=0):
    rng = np.random.default_rng(seed)
    base = np.kron(rng.integers(0, 255, (n, hw[0] // 8, hw[1] // 8, 3)), np.ones((1, 8, 8, 1)))
    return base.astype(np.uint8)


def test_the_checkpoint_loads_through_the_registry_as_a_real_one_and_predicts_unit_normals(moge_checkpoint):
    path, model = moge_checkpoint
    teacher = resolve_teacher("normals", NormalsTeacherConfig(model="moge", checkpoint=str(path), num_tokens=64),
                              allow_download=False)
    assert teacher.checkpoint == str(path) and len(teacher.checkpoint_sha256) == 64
    loaded = loaded_teacher(teacher, "cpu")
    assert loaded is loaded_teacher(teacher, "cpu")  # loaded once per process and kept
    for name, value in model.state_dict().items():
        torch.testing.assert_close(loaded.model.state_dict()[name], value, rtol=0, atol=0)
    out = loaded.predict(images())
    assert len(out) == 2 and out[0]["normals"].shape == (48, 64, 3) and out[0]["normals"].dtype == np.float32
    norm = np.linalg.norm(out[0]["normals"], axis=-1)
    assert np.allclose(norm[norm > 0], 1.0, atol=1e-5) and (norm > 0).mean() > 0.5


def test_moge_s_normal_png_and_mask_png_read_back_by_labelgen_agree_with_the_in_run_conversion(moge_checkpoint,
                                                                                                tmp_path):
    """MoGe's own writer (moge infer --maps: colorize_normal, RGB->BGR, cv2.imwrite; mask * 255) read by
    labelgen's MoGe folder reader = labelgen_normals of the in-memory output, within 8-bit quantisation."""
    from moge.utils.vis import colorize_normal

    path, _ = moge_checkpoint
    output = MoGeNormals(CONFIG, path, "cpu").infer(images(1))
    normal, mask = output["normal"][0], output["mask"][0]
    mask[:10] = False  # some invalid pixels, as a sky gives
    normal = np.where(mask[..., None], normal, 0)  # what infer(apply_mask=True) hands out
    folder = tmp_path / "moge_out"
    folder.mkdir()
    cv2.imwrite(str(folder / "normal.png"), cv2.cvtColor(colorize_normal(normal), cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / "mask.png"), (mask * 255).astype(np.uint8))

    in_run = labelgen_normals(normal, mask)
    from_files = read_moge_normals(folder)
    np.testing.assert_array_equal(read_moge_mask(folder), mask)
    assert (from_files[~mask] == 0).all() and (in_run[~mask] == 0).all()
    assert np.abs(from_files - in_run)[mask].max() < 0.02   # uint8 truncation: < 2/255 per channel, renormalised
    # no sign flip: the in-memory output is already in the frame labelgen's PNG decoding gives
    np.testing.assert_allclose(in_run[mask], normal[mask], atol=1e-5)


def test_missing_and_unexpected_weights_are_errors_naming_them(moge_checkpoint, tmp_path):
    _path, model = moge_checkpoint
    state = dict(model.state_dict())
    dropped = "normal_head.output_blocks.4.weight"
    del state[dropped]
    state["extra_head.weight"] = torch.zeros(1)
    bad = tmp_path / "model.pt"
    torch.save({"model_config": tiny_moge_config(), "model": state}, bad)
    with pytest.raises(ConfigError, match="missing key.*normal_head.output_blocks.4.weight") as err:
        load_moge_model(bad, "cpu")
    assert "unexpected key(s): extra_head.weight" in err.value.message and err.value.kind == "checkpoint_mismatch"
    assert err.value.path == str(bad)


def test_a_folder_holding_model_pt_loads_and_bad_checkpoints_are_config_errors(moge_checkpoint, tmp_path):
    path, _ = moge_checkpoint
    assert load_moge_model(path.parent, "cpu") is not None
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match="not a MoGe-2 checkpoint"):
        load_moge_model(junk, "cpu")
    config = tiny_moge_config()
    del config["normal_head"]
    no_normals = tmp_path / "points_only.pt"
    from moge.model.v2 import MoGeModel

    torch.save({"model_config": config, "model": MoGeModel(**config).state_dict()}, no_normals)
    with pytest.raises(ConfigError, match="no normal head"):
        load_moge_model(no_normals, "cpu")
    with pytest.raises(ConfigError, match="bf16"):
        MoGeNormals(NormalsTeacherConfig(model="moge", precision="bf16"), path, "cpu")
    with pytest.raises(ConfigError, match="needs teachers.normals.checkpoint"):
        MoGeNormals(CONFIG, None, "cpu")


def test_moge_s_depth_exr_read_back_by_labelgen_is_the_in_run_depth_and_is_z_depth_with_k_s_fov(moge_checkpoint,
                                                                                             tmp_path):
    """MoGe's own writer (moge infer --maps: depth.exr the float depth as it is, inf outside the mask, through
    cv2.imwrite; mask.png as mask * 255) read by labelgen's "moge" depth format = the in-run depth exactly; the
    depth is points[..., 2] (z, not the ray length) and MoGe used the focal of the K whose FoV it was given."""
    from labelgen.io.depth import read_depth, sanitize_depth
    from labelgen.io.exr import write_exr
    from labelgen.teachers.moge import fov_x_degrees, labelgen_depth

    path, _ = moge_checkpoint
    image = images(1)
    K = np.array([[[70.0, 0, 32], [0, 70.0, 24], [0, 0, 1]]])
    teacher = MoGeNormals(CONFIG, path, "cpu")
    output = teacher.infer(image, ("depth", "mask", "points", "intrinsics"), fov_x=fov_x_degrees(K, 64))
    depth, mask, points = output["depth"][0], output["mask"][0], output["points"][0]
    assert mask.mean() > 0.5 and np.isinf(depth[~mask]).all()   # infer(apply_mask=True): inf outside its mask
    np.testing.assert_allclose(depth[mask], points[mask][:, 2], rtol=1e-6)
    np.testing.assert_allclose(output["intrinsics"][0][0, 0] * 64, K[0, 0, 0], rtol=1e-5)  # normalised fx

    folder = tmp_path / "moge_out"
    folder.mkdir()
    try:   # MoGe's line; OpenCV wheels built without OpenEXR cannot write it: the same one-channel float file
        assert cv2.imwrite(str(folder / "depth.exr"), depth, [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT])
    except cv2.error:
        write_exr(folder / "depth.exr", depth)
    cv2.imwrite(str(folder / "mask.png"), (mask * 255).astype(np.uint8))
    from_files = sanitize_depth(read_depth(folder, "moge"), path=folder)
    in_run = teacher.predict(image, K=K)[0]["depth"]
    np.testing.assert_array_equal(from_files, in_run)
    np.testing.assert_array_equal(in_run, labelgen_depth(depth, mask))
    assert (in_run[~mask] == 0).all() and (in_run[mask] > 0).all()
